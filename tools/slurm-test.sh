#!/usr/bin/env bash
# A real SLURM test of `emrl slurm`: a single-node cluster on this machine (munged,
# slurmctld and slurmd on localhost, from a slurm.conf generated in a temporary folder),
# the script of `emrl slurm all --quick --shards 4` submitted to it — first shards 0-2
# only, whose merge must fail naming shard 3, then shard 3 alone (as after a lost
# shard), whose merge must succeed — and the merged results compared with an unsharded `emrl reproduce all --quick` (every file equal but
# the wall_s column and fields, and the run times in REPORT.md).
#
# Usage: tools/slurm-test.sh          (as root; installs slurm-wlm and munge with apt-get
#                                      when they are missing)
# Env:   EMRL=path/to/emrl            (default: target/debug/emrl, built if missing)
#        SLURM_TEST_TIMEOUT=seconds   (default 480: the wait for the jobs)
#        SLURM_TEST_KEEP=1            (keep the temporary folder, for its logs)
# Everything it starts (munged, slurmctld, slurmd) is stopped at the end, by pid,
# however the script ends; it touches no system configuration (/etc/slurm, /etc/munge).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
timeout_s=${SLURM_TEST_TIMEOUT:-480}
started=$(date +%s)
say() { echo "slurm-test: $*" >&2; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    if [ "$(id -u)" != 0 ]; then
        say "slurm-wlm and munge are not installed and this is not root: cannot install them"
        exit 1
    fi
    say "installing slurm-wlm and munge (apt-get)"
    export DEBIAN_FRONTEND=noninteractive
    timeout 600 apt-get update -qq >/dev/null
    timeout 900 apt-get install -y -qq slurm-wlm munge >/dev/null
fi

emrl=${EMRL:-$root/target/debug/emrl}
if [ ! -x "$emrl" ]; then
    say "building $emrl"
    cargo build --locked --bin emrl
fi
case "$emrl" in /*) ;; *) emrl="$root/$emrl" ;; esac

d=$(mktemp -d /tmp/emrl-slurm-test.XXXXXX)
chmod 711 "$d"
pids=()
cleanup() {
    local rc=$?
    for p in "${pids[@]}"; do
        kill "$p" 2>/dev/null || true
    done
    for p in "${pids[@]}"; do
        # Wait (bounded) for each daemon we started to exit.
        for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$p" 2>/dev/null || true
    done
    if [ "$rc" != 0 ]; then
        for f in "$d"/*.log "$d"/out/slurm-logs/*; do
            [ -f "$f" ] && { echo "--- $f" >&2; tail -n 30 "$f" >&2; }
        done
    fi
    if [ "${SLURM_TEST_KEEP:-0}" = 1 ]; then say "kept $d"; else rm -rf "$d"; fi
    say "cluster stopped ($(( $(date +%s) - started )) s in all)"
    exit "$rc"
}
trap cleanup EXIT

# munge: a key of our own and a socket in the temporary folder.
dd if=/dev/urandom of="$d/munge.key" bs=1024 count=1 status=none
chmod 600 "$d/munge.key"
munged --foreground --force --key-file="$d/munge.key" --socket="$d/munge.socket" \
    --pid-file="$d/munged.pid" --log-file="$d/munged.log" --seed-file="$d/munged.seed" \
    >>"$d/munged.log" 2>&1 &
pids+=($!)
for _ in $(seq 50); do [ -S "$d/munge.socket" ] && break; sleep 0.1; done
[ -S "$d/munge.socket" ] || { say "munged did not start"; exit 1; }

# slurm.conf: one node (this machine, as slurmd -C reports it), one partition.
node=$(hostname -s)
nodeline=$(slurmd -C | head -n 1 | sed 's/ UpTime=.*//')
port=$(( 20000 + RANDOM % 20000 ))
mkdir -p "$d/state" "$d/spool"
cat >"$d/slurm.conf" <<EOF
ClusterName=emrltest
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$d/munge.socket
StateSaveLocation=$d/state
SlurmdSpoolDir=$d/spool
SlurmctldPidFile=$d/slurmctld.pid
SlurmdPidFile=$d/slurmd.pid
SlurmctldLogFile=$d/slurmctld.log
SlurmdLogFile=$d/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
SlurmdTimeout=60
MinJobAge=600
$nodeline NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=emrl Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$d/slurm.conf"

slurmctld -D -i -f "$SLURM_CONF" >>"$d/slurmctld.log" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" -N "$node" >>"$d/slurmd.log" 2>&1 &
pids+=($!)
up=0
for _ in $(seq 120); do
    if sinfo -h -N -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then up=1; break; fi
    sleep 0.5
done
[ "$up" = 1 ] || { say "the node did not come up: $(sinfo -N 2>&1 || true)"; exit 1; }
say "cluster up: $(sinfo -h -N -o '%N %T %c CPUs' 2>&1)"

# The sharded run, through the script emrl writes.
out="$d/out"
"$emrl" slurm all --quick --shards 4 --cpus 1 --time 00:10:00 --out "$out" \
    --write "$d/submit.sh"
# A shard lost: submit shards 0-2 only. Their merge must fail, naming shard 3's trials.
wait_job() { # job id -> its final state (or "timeout")
    local st=""
    while [ "$(date +%s)" -lt "$deadline" ]; do
        st=$(scontrol show job "$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
        case "$st" in
            COMPLETED|FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY) echo "$st"; return ;;
        esac
        sleep 1
    done
    echo timeout
}
merge_of() { sed -n 's/.*merge: job \([0-9]*\).*/\1/p' "$1"; }
deadline=$(( $(date +%s) + timeout_s ))
bash "$d/submit.sh" 0-2 >"$d/submit1.log"
cat "$d/submit1.log" >&2
merge=$(merge_of "$d/submit1.log")
[ -n "$merge" ] || { say "no merge job id in the submit output"; exit 1; }

# Meanwhile, the unsharded run to compare with.
whole="$d/whole"
"$emrl" reproduce all --quick --jobs 1 --out "$whole" 2>"$d/whole.log"

state=$(wait_job "$merge")
say "merge job $merge without shard 3: $state"
[ "$state" = FAILED ] || { say "the merge without shard 3 should have failed"; exit 1; }
grep -q "resubmit array index 3" "$out/slurm-logs/merge.out" \
    || { say "the failed merge does not name shard 3"; exit 1; }
say "it said: $(grep -m1 'not finished' "$out/slurm-logs/merge.out" | cut -c1-160)..."

# Resubmit only array index 3, and a new merge.
bash "$d/submit.sh" 3 >"$d/submit2.log"
cat "$d/submit2.log" >&2
merge=$(merge_of "$d/submit2.log")
state=$(wait_job "$merge")
say "merge job $merge after resubmitting shard 3: $state"
[ "$state" = COMPLETED ] || { say "the merge job did not complete"; exit 1; }
for k in 0 1 2 3; do
    grep -q "shard $k/4: done" "$out/slurm-logs/shard-$k.out" \
        || { say "shard $k did not finish (see its log)"; exit 1; }
done
grep -Eq "all: [0-9]+ experiments in .* \(0 failed\)" "$out/slurm-logs/merge.out" \
    || { say "the merge job did not assemble the run"; exit 1; }

# Compare every file but the lock files, the manifests (digests of files with wall_s)
# and the shards' own files; episodes.csv and trial files without wall_s (the last
# column), summary.json without its wall_s fields, REPORT.md without run times
# and its wall s and µs/step columns.
python3 - "$whole" "$out" <<'EOF'
import json, os, re, sys
whole, sharded = sys.argv[1], sys.argv[2]
skip = re.compile(r"(\.lock|manifest\.json|shards\.json)$")
def norm(path, data):
    if path.endswith("summary.json"):
        def strip(v):
            if isinstance(v, dict):
                return {k: strip(x) for k, x in v.items() if k != "wall_s"}
            if isinstance(v, list):
                return [strip(x) for x in v]
            return v
        return json.dumps(strip(json.loads(data)), sort_keys=True).encode()
    if path.endswith("episodes.csv") or "/trials/" in path and path.endswith(".csv") and "policy." not in path:
        return b"\n".join(l.rsplit(b",", 1)[0] for l in data.splitlines())
    if path.endswith("REPORT.md"):
        t = data.decode()
        t = re.sub(r"total run time [0-9.]+ s", "total run time T", t)
        t = re.sub(r"run time [0-9.]+ s", "run time T", t)
        # a method row ends in "| wall s | µs/step |" (µs/step "—" without steps)
        t = re.sub(r"\| [0-9.]+ \| (?:[0-9.]+|—) \|\n", "| W | U |\n", t)
        return t.encode()
    return data
n, bad = 0, []
for dirpath, _, names in os.walk(whole):
    for name in names:
        p = os.path.join(dirpath, name)
        rel = os.path.relpath(p, whole)
        if skip.search(rel):
            continue
        q = os.path.join(sharded, rel)
        if not os.path.exists(q):
            bad.append(rel + " (missing in the sharded run)")
            continue
        n += 1
        if norm(rel, open(p, "rb").read()) != norm(rel, open(q, "rb").read()):
            bad.append(rel)
if bad:
    print("slurm-test: files that differ:", *bad, sep="\n  ", file=sys.stderr)
    sys.exit(1)
print(f"slurm-test: {n} files equal to the unsharded run's (but wall_s)", file=sys.stderr)
EOF
say "passed"
