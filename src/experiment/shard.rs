//! Shards: one run split into N parts that run anywhere (a SLURM job array) into one
//! shared results folder, and merged afterwards into the files an unsharded run writes.
//!
//! **Units.** A run's units are its (experiment, method, trial) triples — the jobs of
//! [`super::runner`]. [`split`] deals them to N shards deterministically from the
//! experiment files and the run's settings alone, so every shard computes the same
//! split without talking to the others.
//!
//! **Expected cost.** Each unit is weighted by [`expected_cost`]: episodes × expected
//! steps per episode ([`expected_steps`], the domain's own figure) × the method's cost
//! per step ([`step_cost`], µs on one core, fitted to the measured full run in
//! `evidence/reproduction/REPORT.md`: online-EM 50; LSTD and online LSPI 2 + 10⁻⁴·F² for F
//! RBF features, which fits their dense F × F updates from the chain's 196 features to
//! Puddle World's 1600; Sarsa(λ) 1; random 0.1). It only balances the shards; results
//! never depend on it.
//!
//! **Balance.** [`split`] is longest-processing-time first: units in decreasing cost
//! (ties by key) each go to the least-loaded shard (ties to the lowest index). So every
//! shard's load is at most `total / N + max unit cost` (the load of the shard a unit
//! joins is at most the mean before it joins) — checked by the tests for N = 1 … 64.
//!
//! **Seeds.** A trial's streams derive from (seed, experiment id, trial, role), never from
//! the shard, so sharded and unsharded runs write the same trial files (but `wall_s`).

use super::spec::{ExperimentError, ExperimentSpec, MethodEntry};
use crate::env::DomainSpec;
use std::collections::{BTreeMap, BTreeSet};

/// The most shards a run may be split into.
pub const MAX_SHARDS: usize = 100_000;

/// Shard `index` of `count` (`0 <= index < count`), written `K/N` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `K/N` (`0 <= K < N <= MAX_SHARDS`); the error says what is allowed.
    pub fn parse(text: &str) -> Result<Shard, ExperimentError> {
        let bad = |why: &str| ExperimentError::ShardArgument {
            text: text.to_string(),
            why: why.to_string(),
            max: MAX_SHARDS,
        };
        let (k, n) = text.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let k: usize = k.trim().parse().map_err(|_| bad("K is not an integer"))?;
        let n: usize = n.trim().parse().map_err(|_| bad("N is not an integer"))?;
        if n == 0 || n > MAX_SHARDS {
            return Err(bad("N out of range"));
        }
        if k >= n {
            return Err(bad("K must be below N"));
        }
        Ok(Shard { index: k, count: n })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One unit of a run: trial `trial` of method `label` in experiment `experiment`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Unit {
    pub experiment: String,
    pub label: String,
    pub trial: usize,
}

/// Expected steps per episode of a domain table (`[domain]`): the domain's own rough
/// figure ([`crate::env::DomainInfo::expected_steps`]), 100 for a table that does not parse.
pub fn expected_steps(domain: &toml::Table) -> f64 {
    DomainSpec::info_of_table(domain).map_or(100.0, |i| i.expected_steps)
}

/// State dimensions and actions of a domain table (for the feature count of RBF
/// methods), (2, 4) for a table that does not parse.
fn domain_shape(domain: &toml::Table) -> (usize, usize) {
    DomainSpec::info_of_table(domain).map_or((2, 4), |i| (i.obs_dim, i.n_actions))
}

/// The features of an RBF method: kernels (the grid's `counts`, one for every dimension
/// or one per dimension, default 20; or the lengths of `centres`) × actions.
fn rbf_features(entry: &MethodEntry, dim: usize, actions: usize) -> f64 {
    let rbf = entry.params.get("rbf").and_then(|v| v.as_table());
    let list = |k: &str| {
        rbf.and_then(|t| t.get(k))
            .and_then(|v| v.as_array())
            .cloned()
            .unwrap_or_default()
    };
    let centres = list("centres");
    let kernels: f64 = if !centres.is_empty() {
        centres
            .iter()
            .map(|c| c.as_array().map_or(1.0, |a| a.len().max(1) as f64))
            .product()
    } else {
        let counts: Vec<f64> = list("counts")
            .iter()
            .filter_map(|v| v.as_integer())
            .map(|c| c.max(1) as f64)
            .collect();
        match counts.len() {
            0 => 20f64.powi(dim as i32),
            1 => counts[0].powi(dim as i32),
            _ => counts.iter().product(),
        }
    };
    kernels * actions as f64
}

/// Expected cost of one step of a method in µs on one core (see the module docs):
/// online-EM 50; LSTD and online LSPI 2 + 10⁻⁴·F² for F features (their dense F × F
/// updates); Sarsa(λ) 1; random 0.1; cluster-rmax 15 (its fig4 runs: 10–20, planning
/// included).
pub fn step_cost(spec: &ExperimentSpec, entry: &MethodEntry) -> f64 {
    let (dim, actions) = domain_shape(&spec.domain);
    // Policy evaluation folds the policy into the domain: one action.
    let actions = if spec.policy.is_some() { 1 } else { actions };
    match entry.method.as_str() {
        "online-em" => 50.0,
        "online-lspi" | "lstd" => {
            let f = rbf_features(entry, dim, actions).min(1e5);
            2.0 + 1e-4 * f * f
        }
        "sarsa-lambda" => 1.0,
        "random" => 0.1,
        "cluster-rmax" => 15.0,
        _ => 10.0,
    }
}

/// The expected cost of one trial of `entry` in `spec` with `episodes` episodes (µs).
pub fn expected_cost(spec: &ExperimentSpec, entry: &MethodEntry, episodes: usize) -> f64 {
    episodes as f64 * expected_steps(&spec.domain) * step_cost(spec, entry)
}

/// The units of one experiment with their expected costs, in (method order, trial) order.
pub fn units_of(spec: &ExperimentSpec, trials: usize, episodes: usize) -> Vec<(Unit, f64)> {
    spec.methods
        .iter()
        .flat_map(|entry| {
            let cost = expected_cost(spec, entry, episodes);
            (0..trials).map(move |t| {
                (
                    Unit {
                        experiment: spec.id.clone(),
                        label: entry.label().to_string(),
                        trial: t,
                    },
                    cost,
                )
            })
        })
        .collect()
}

/// Deals `units` to `n` shards (longest expected cost first, each to the least-loaded
/// shard): `result[k]` is shard k's units, in key order. Deterministic: the same units
/// give the same split whatever their order.
pub fn split(units: &[(Unit, f64)], n: usize) -> Vec<Vec<Unit>> {
    let n = n.max(1);
    let mut order: Vec<&(Unit, f64)> = units.iter().collect();
    // Non-finite or negative costs count as zero (they cannot come from expected_cost).
    let cost = |c: f64| if c.is_finite() && c > 0.0 { c } else { 0.0 };
    order.sort_by(|a, b| cost(b.1).total_cmp(&cost(a.1)).then_with(|| a.0.cmp(&b.0)));
    let mut load = vec![0.0f64; n];
    let mut shards: Vec<Vec<Unit>> = vec![Vec::new(); n];
    for (u, c) in order {
        let k = (0..n)
            .min_by(|&i, &j| load[i].total_cmp(&load[j]).then(i.cmp(&j)))
            .unwrap_or(0);
        load[k] += cost(*c);
        shards[k].push(u.clone());
    }
    for s in &mut shards {
        s.sort();
    }
    shards
}

/// What one shard runs of each experiment: `(label, trial)` pairs by experiment id.
pub type Assignment = BTreeMap<String, BTreeSet<(String, usize)>>;

/// The units of shard `shard` over `runs` (each experiment with its trials and
/// episodes), by experiment; experiments without units of this shard are absent.
pub fn assignment(runs: &[(&ExperimentSpec, usize, usize)], shard: Shard) -> Assignment {
    let units: Vec<(Unit, f64)> = runs
        .iter()
        .flat_map(|(spec, t, e)| units_of(spec, *t, *e))
        .collect();
    let mut out = Assignment::new();
    if let Some(mine) = split(&units, shard.count).into_iter().nth(shard.index) {
        for u in mine {
            out.entry(u.experiment)
                .or_default()
                .insert((u.label, u.trial));
        }
    }
    out
}

/// Which shard of `count` runs each unit over `runs`.
pub fn owners(runs: &[(&ExperimentSpec, usize, usize)], count: usize) -> BTreeMap<Unit, usize> {
    let units: Vec<(Unit, f64)> = runs
        .iter()
        .flat_map(|(spec, t, e)| units_of(spec, *t, *e))
        .collect();
    split(&units, count)
        .into_iter()
        .enumerate()
        .flat_map(|(k, us)| us.into_iter().map(move |u| (u, k)))
        .collect()
}

/// The shards (of `count`, split over `runs`) that hold the `missing` trials of
/// `experiment` (by label, as [`ExperimentError::MissingTrials`] lists them): the array
/// indices to resubmit.
pub fn holders(
    runs: &[(&ExperimentSpec, usize, usize)],
    count: usize,
    experiment: &str,
    missing: &[(String, Vec<usize>)],
) -> BTreeSet<usize> {
    let owners = owners(runs, count);
    missing
        .iter()
        .flat_map(|(label, trials)| {
            trials.iter().map(move |&trial| Unit {
                experiment: experiment.to_string(),
                label: label.clone(),
                trial,
            })
        })
        .filter_map(|u| owners.get(&u).copied())
        .collect()
}

/// What a shard of a run is: the shard, the experiments the run was split over (its
/// scope, in order), and this experiment's units of it.
#[derive(Debug, Clone)]
pub struct ShardRun {
    pub shard: Shard,
    pub scope: Vec<String>,
    pub units: BTreeSet<(String, usize)>,
}

/// What `emrl slurm` writes into its submit script.
#[derive(Debug, Clone)]
pub struct SlurmJob {
    /// The `emrl` binary the nodes run (an absolute path on the shared filesystem).
    pub emrl: std::path::PathBuf,
    /// The run, without `--shard`, `--merge`, `--jobs` and `--out`: e.g.
    /// `["reproduce", "all", "--quick"]`.
    pub command: Vec<String>,
    /// The shared results root (absolute).
    pub out: std::path::PathBuf,
    pub shards: usize,
    pub partition: Option<String>,
    pub time: Option<String>,
    /// CPUs per shard (also its `--jobs`).
    pub cpus: usize,
}

/// Quotes `s` for a POSIX shell: a word of letters, digits and `-_./=:,+@%` as it is,
/// anything else in single quotes (a `'` in it written `'\''`). Inside single quotes
/// the shell expands nothing, so the result is one word that stands for `s` exactly —
/// as long as it is not itself put inside double quotes or a comment, and `s` has no
/// control character (which [`script_value`] refuses).
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Checks a value that goes into the submit script: UTF-8 text without control
/// characters (newline, carriage return, tab, NUL, any other C0 or C1 control or DEL).
/// `what` names the flag or argument it came from (`--out`, `FILE`, …).
pub fn script_value<'a>(
    what: &str,
    value: &'a std::ffi::OsStr,
) -> Result<&'a str, ExperimentError> {
    let bad = |why: String| ExperimentError::ScriptValue {
        what: what.to_string(),
        value: format!("{:?}", value.to_string_lossy()),
        why,
    };
    let text = value
        .to_str()
        .ok_or_else(|| bad("is not UTF-8 text".to_string()))?;
    if let Some((at, c)) = text.char_indices().find(|(_, c)| c.is_control()) {
        let name = match c {
            '\n' => "a newline".to_string(),
            '\r' => "a carriage return".to_string(),
            '\t' => "a tab".to_string(),
            '\0' => "a NUL".to_string(),
            c => format!("the control character U+{:04X}", c as u32),
        };
        return Err(bad(format!("has {name} at byte {at}")));
    }
    Ok(text)
}

/// The submit script of a sharded run on SLURM: a bash script that submits the shards
/// as one job array (`--array`, each task running `--shard $SLURM_ARRAY_TASK_ID/N`) and
/// a merge job that starts once every task has succeeded
/// (`--dependency=afterok:<array job id>`, the id captured with `sbatch --parsable`).
/// Its one optional argument is the array indices to submit (default `0-(N-1)`): after
/// a failure, `bash submit.sh 3` (or `3,5`) reruns only those shards — which resume, as
/// any run does — and submits a new merge.
///
/// Every value of `job` is checked by [`script_value`] (a control character is refused,
/// naming the field) and written once, quoted by [`shell_quote`], as a word of a command
/// or of a variable assignment: never inside double quotes, a comment or a here-document
/// delimiter. The outer script uses the values through `"$emrl"`-style expansions (which
/// the shell does not re-read); the two here-documents (the jobs' scripts) are quoted
/// (`<<'EMRL_SHARD'`), so their text reaches `sbatch` as written and each value in it is
/// quoted again for the job's own shell. sbatch's `%` patterns in the log path are
/// escaped (`%%`), so a `%` in `--out` names the folder it says.
pub fn slurm_script(job: &SlurmJob) -> Result<String, ExperimentError> {
    let q = |s: &str| shell_quote(s);
    let emrl_text = script_value("--emrl", job.emrl.as_os_str())?;
    let out_text = script_value("--out", job.out.as_os_str())?;
    let mut run = Vec::new();
    for (i, a) in job.command.iter().enumerate() {
        let what = if i == 1 {
            "the experiment (ID or FILE)"
        } else {
            "the run's arguments"
        };
        run.push(q(script_value(what, std::ffi::OsStr::new(a))?));
    }
    let run = run.join(" ");
    let emrl = q(emrl_text);
    let out = q(out_text);
    let logs = q(&format!("{}/slurm-logs", out_text.replace('%', "%%")));
    let n = job.shards.max(1);
    let mut opts = vec![format!("--cpus-per-task={}", job.cpus.max(1))];
    if let Some(p) = &job.partition {
        let p = script_value("--partition", std::ffi::OsStr::new(p))?;
        opts.push(q(&format!("--partition={p}")));
    }
    if let Some(t) = &job.time {
        let t = script_value("--time", std::ffi::OsStr::new(t))?;
        opts.push(q(&format!("--time={t}")));
    }
    let opts = opts.join(" ");
    Ok(format!(
        r#"#!/usr/bin/env bash
# Written by `emrl slurm`: a sharded emrl run on SLURM (the job script below, with
# --shard K/{n}), split into {n} shards (one job array), then merged by a job that waits
# for all of them.
# Usage: bash THIS_SCRIPT [INDICES]   (INDICES: the array indices to submit, default 0-{last};
# after a failure pass only the failed ones, e.g. 3 or 3,5: they resume, then a new merge runs).
set -euo pipefail
indices="${{1:-0-{last}}}"
out={out}
logs={logs}
mkdir -p -- "$out/slurm-logs"
array=$(sbatch --parsable --job-name=emrl-shards --array="$indices" {opts} \
    --output="$logs/shard-%a.out" <<'EMRL_SHARD'
#!/bin/bash
set -euo pipefail
exec {emrl} {run} --shard "$SLURM_ARRAY_TASK_ID/{n}" --jobs "${{SLURM_CPUS_PER_TASK:-1}}" --out {out}
EMRL_SHARD
)
array="${{array%%;*}}"
merge=$(sbatch --parsable --job-name=emrl-merge --dependency="afterok:$array" {opts} \
    --output="$logs/merge.out" <<'EMRL_MERGE'
#!/bin/bash
set -euo pipefail
exec {emrl} {run} --merge --jobs "${{SLURM_CPUS_PER_TASK:-1}}" --out {out}
EMRL_MERGE
)
merge="${{merge%%;*}}"
printf 'emrl: shards: job %s (array %s of 0-{last}); merge: job %s (after all succeed)\n' "$array" "$indices" "$merge"
printf 'emrl: logs in %s/slurm-logs; results in %s\n' "$out" "$out"
"#,
        last = n - 1,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn specs() -> Vec<(ExperimentSpec, usize, usize)> {
        super::super::spec::all_ids()
            .into_iter()
            .map(|id| {
                let s = super::super::spec::shipped_spec(id).unwrap();
                let (t, e) = s.scale(false, None, None);
                (s, t, e)
            })
            .collect()
    }

    #[test]
    fn the_script_runs_every_shard_then_the_merge() {
        let s = slurm_script(&SlurmJob {
            emrl: "/opt/emrl bin/emrl".into(),
            command: vec!["reproduce".into(), "all".into(), "--quick".into()],
            out: "/shared/res".into(),
            shards: 4,
            partition: Some("short".into()),
            time: Some("00:10:00".into()),
            cpus: 2,
        })
        .unwrap();
        assert!(s.contains(r#"--array="$indices""#) && s.contains(r#"indices="${1:-0-3}""#));
        assert!(s.contains(
            r#"exec '/opt/emrl bin/emrl' reproduce all --quick --shard "$SLURM_ARRAY_TASK_ID/4""#
        ));
        assert!(s.contains("--merge") && s.contains(r#"--dependency="afterok:$array""#));
        assert!(s.contains("--partition=short --time=00:10:00") && s.contains("--cpus-per-task=2"));
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }

    #[test]
    fn shard_parsing_names_what_is_allowed() {
        assert_eq!(Shard::parse("3/4").unwrap(), Shard { index: 3, count: 4 });
        for bad in ["4/4", "1", "a/2", "0/0", "-1/3", "1/x", "0/1000000"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("--shard") && e.contains("0 <= K < N"), "{e}");
        }
    }

    #[test]
    fn every_unit_is_in_exactly_one_shard_and_shards_are_balanced() {
        let runs = specs();
        let units: Vec<(Unit, f64)> = runs
            .iter()
            .flat_map(|(s, t, e)| units_of(s, *t, *e))
            .collect();
        let all: BTreeSet<Unit> = units.iter().map(|u| u.0.clone()).collect();
        assert_eq!(all.len(), units.len(), "units are distinct");
        let cost: BTreeMap<&Unit, f64> = units.iter().map(|(u, c)| (u, *c)).collect();
        let total: f64 = units.iter().map(|u| u.1).sum();
        let max = units.iter().map(|u| u.1).fold(0.0, f64::max);
        for n in 1..=64 {
            let shards = split(&units, n);
            assert_eq!(shards.len(), n);
            let mut seen = BTreeSet::new();
            for s in &shards {
                for u in s {
                    assert!(seen.insert(u.clone()), "n = {n}: {u:?} twice");
                }
                let load: f64 = s.iter().map(|u| cost[u]).sum();
                assert!(
                    load <= total / n as f64 + max + 1e-6 * total,
                    "n = {n}: load {load}, mean {}, max unit {max}",
                    total / n as f64
                );
            }
            assert_eq!(seen, all, "n = {n}: every unit once");
            // The same split whatever the order of the units.
            let mut rev = units.clone();
            rev.reverse();
            assert_eq!(split(&rev, n), shards, "n = {n}");
        }
    }

    #[test]
    fn assignments_and_owners_agree() {
        let runs = specs();
        let refs: Vec<(&ExperimentSpec, usize, usize)> =
            runs.iter().map(|(s, t, e)| (s, *t, *e)).collect();
        let owners = owners(&refs, 7);
        let mut n = 0;
        for k in 0..7 {
            let a = assignment(&refs, Shard { index: k, count: 7 });
            for (exp, us) in a {
                for (label, trial) in us {
                    n += 1;
                    let u = Unit {
                        experiment: exp.clone(),
                        label,
                        trial,
                    };
                    assert_eq!(owners[&u], k);
                }
            }
        }
        assert_eq!(n, owners.len());
    }
}
