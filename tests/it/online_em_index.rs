//! The spatial index (`docs/method.md` §2.6) against the full scan: the same
//! winner and creation decision at every step (on random streams and on the
//! streams of real Mountain Car and Puddle World runs), posteriors within
//! `INDEX_TOLERANCE`, and the readouts on values within their stated bounds.

use emrl::agent::online_em::{
    cluster_q_normalised, cluster_q_optimistic, OnlineEmAgent, OnlineEmParams,
};
use emrl::agent::Agent;
use emrl::cluster::index::INDEX_TOLERANCE;
use emrl::cluster::mixture::{Mixture, MixtureConfig, MixtureParams, Search, UpdateMode};
use emrl::env::mountain_car::{MountainCar, MountainCarParams};
use emrl::env::puddle_world::{PuddleWorld, PuddleWorldParams};
use emrl::env::Environment;
use emrl::seed::rng_from_seed;
use rand::Rng;

/// What the full scan decides on the same state, and its posteriors.
fn full_scan_of(mix: &Mixture, s: &[f64], a: usize) -> (usize, bool, Vec<f64>) {
    let mut full = mix.clone();
    full.set_search(Search::FullScan);
    let st = full.assign(s, a);
    (st.winner, st.created, full.posteriors().to_vec())
}

/// Checks the indexed readouts against the full scan's at `s`, with random values.
fn check_readouts(mix: &Mixture, full: &Mixture, s: &[f64], v: &[f64]) -> usize {
    let m = mix.num_actions();
    let vmax = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let (known, v_opt) = (5.0, 0.0);
    let (mut qi, mut qf) = (vec![0.0; m], vec![0.0; m]);
    let (mut wi, mut wf) = (vec![0.0; m], vec![0.0; m]);
    cluster_q_optimistic(mix, v, m, known, v_opt, s, &mut qi, Some(&mut wi));
    cluster_q_optimistic(full, v, m, known, v_opt, s, &mut qf, Some(&mut wf));
    let bound = 2.0 * INDEX_TOLERANCE * vmax.max(v_opt) + 1e-12 * vmax;
    for a in 0..m {
        assert!(
            (qi[a] - qf[a]).abs() <= bound,
            "optimistic {qi:?} vs {qf:?}"
        );
        assert!((wi[a] - wf[a]).abs() <= INDEX_TOLERANCE * known + 1e-12 * wf[a]);
    }
    cluster_q_normalised(mix, v, m, s, &mut qi);
    cluster_q_normalised(full, v, m, s, &mut qf);
    let bound = 2.0 * INDEX_TOLERANCE * vmax + 1e-12 * vmax;
    for a in 0..m {
        assert!(
            (qi[a] - qf[a]).abs() <= bound,
            "normalised {qi:?} vs {qf:?}"
        );
    }
    mix.for_each_kernel(s, INDEX_TOLERANCE / mix.len().max(1) as f64, |_, _| {})
}

/// Replays `(s, a)` samples into an indexed mixture and, at every step, compares
/// its decision with the full scan's on the same state; a second mixture with
/// the full scan runs the same stream alongside and must decide the same.
/// Returns (clusters, steps at which the index skipped clusters in a readout).
fn replay(
    cfg: &MixtureConfig,
    samples: &[(Vec<f64>, usize)],
    lambda: f64,
    seed: u64,
) -> (usize, usize) {
    let mut p = cfg.params().clone();
    p.search = Search::Index;
    let mut mix = Mixture::new(p.clone().check().unwrap());
    p.search = Search::FullScan;
    let mut along = Mixture::new(p.check().unwrap());
    let mut rng = rng_from_seed(seed);
    let mut skipping = 0;
    for (t, (s, a)) in samples.iter().enumerate() {
        if !mix.is_empty() {
            let (w, created, z_full) = full_scan_of(&mix, s, *a);
            let st = mix.clone().assign(s, *a);
            assert_eq!((st.winner, st.created), (w, created), "step {t}");
            let mut probe = mix.clone();
            probe.assign(s, *a);
            for (j, (zi, zf)) in probe.posteriors().iter().zip(&z_full).enumerate() {
                assert!(
                    (zi - zf).abs() <= 1.01 * INDEX_TOLERANCE + 1e-15,
                    "step {t}: z[{j}] {zi} vs {zf}"
                );
            }
            if t % 7 == 0 {
                let v: Vec<f64> = (0..mix.len()).map(|_| -100.0 * rng.gen::<f64>()).collect();
                let mut full = mix.clone();
                full.set_search(Search::FullScan);
                if check_readouts(&mix, &full, s, &v) > 0 {
                    skipping += 1;
                }
            }
        }
        let si = mix.observe(s, *a, lambda);
        let sf = along.observe(s, *a, lambda);
        assert_eq!(si, sf, "step {t}: the full-scan run decided otherwise");
    }
    assert_eq!(mix.len(), along.len());
    (mix.len(), skipping)
}

#[test]
fn random_streams_decide_as_the_full_scan() {
    // (dim, actions, floor std, Σ₀ std, update, π in the E-step)
    let cases = [
        (1usize, 4usize, 0.01, 0.01, UpdateMode::Winner, false),
        (2, 8, 0.02, 0.02, UpdateMode::Winner, false),
        (2, 4, 0.02, 0.05, UpdateMode::Soft, false),
        (2, 4, 0.025, 0.025, UpdateMode::Stepwise, false),
        (2, 2, 0.02, 0.02, UpdateMode::Winner, true),
        (3, 3, 0.06, 0.1, UpdateMode::Soft, false),
        (5, 2, 0.1, 0.1, UpdateMode::Winner, false),
    ];
    for (i, &(dim, m, floor, sigma0, update, pi)) in cases.iter().enumerate() {
        let mut p = MixtureParams::new(dim, m, vec![floor * floor; dim]);
        p.sigma0 = vec![sigma0 * sigma0; dim];
        p.update = update;
        p.estep_uses_pi = pi;
        let cfg = p.check().unwrap();
        let mut rng = rng_from_seed(100 + i as u64);
        let mut s = vec![0.5; dim];
        let mut samples = Vec::new();
        for t in 0..2500 {
            if t % 50 == 0 {
                s.iter_mut().for_each(|x| *x = rng.gen());
            }
            for x in s.iter_mut() {
                *x = (*x + rng.gen_range(-0.03..0.03f64)).clamp(0.0, 1.0);
            }
            samples.push((s.clone(), rng.gen_range(0..m)));
        }
        let (k, skipping) = replay(&cfg, &samples, 0.09, i as u64);
        eprintln!("case {i}: k = {k}, the index skipped clusters in {skipping} readouts");
        if dim <= 2 {
            assert!(
                skipping > 0,
                "case {i}: the index never skipped a cluster (k = {k})"
            );
        }
    }
}

/// The samples the default agent clusters on a real run (its own observations and
/// greedy choices).
fn record(env: &mut dyn Environment, steps: usize) -> (MixtureConfig, Vec<(Vec<f64>, usize)>) {
    let p = OnlineEmParams::default();
    let checked = p.check(env.bounds(), env.num_actions()).unwrap();
    let mut agent = OnlineEmAgent::new(&p, env.bounds(), env.num_actions(), 7).unwrap();
    let mut samples = Vec::new();
    let mut episode = 0;
    while samples.len() < steps {
        let obs = env.reset(Some(episode));
        episode += 1;
        let mut a = agent.begin_episode(&obs).unwrap();
        samples.push((obs, a));
        loop {
            let o = env.step(a).unwrap();
            match agent
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap()
            {
                Some(next) => {
                    samples.push((o.observation, next));
                    a = next;
                }
                None => break,
            }
        }
    }
    (checked.mixture().clone(), samples)
}

#[test]
fn mountain_car_and_puddle_world_streams_decide_as_the_full_scan() {
    let mut mc = MountainCar::new(&MountainCarParams::default()).unwrap();
    let (cfg, samples) = record(&mut mc, 12_000);
    assert_eq!(
        cfg.search(),
        Search::FullScan,
        "the default scans every cluster"
    );
    let (k, skipping) = replay(&cfg, &samples, 0.09, 1);
    eprintln!(
        "mountain car: {} samples, k = {k}, skipping in {skipping} readouts",
        samples.len()
    );
    let mut pw = PuddleWorld::new(&PuddleWorldParams::default()).unwrap();
    let (cfg, samples) = record(&mut pw, 12_000);
    let (k, skipping) = replay(&cfg, &samples, 0.09, 2);
    eprintln!(
        "puddle world: {} samples, k = {k}, skipping in {skipping} readouts",
        samples.len()
    );
}

/// A saved and restored mixture reads exactly what the original does (the index
/// visits in an order fixed by the state).
#[test]
fn a_restored_mixture_reads_bit_for_bit() {
    let mut p = MixtureParams::new(2, 4, vec![0.02f64.powi(2); 2]);
    p.search = Search::Index;
    let cfg = p.check().unwrap();
    let mut mix = Mixture::new(cfg.clone());
    let mut rng = rng_from_seed(5);
    let mut s = [0.5, 0.5];
    for t in 0..4000 {
        if t % 40 == 0 {
            s = [rng.gen(), rng.gen()];
        }
        s[0] = (s[0] + rng.gen_range(-0.03..0.03f64)).clamp(0.0, 1.0);
        s[1] = (s[1] + rng.gen_range(-0.03..0.03f64)).clamp(0.0, 1.0);
        mix.observe(&s, rng.gen_range(0..4), 0.09);
    }
    let back = Mixture::from_state(cfg, mix.state()).unwrap();
    let v: Vec<f64> = (0..mix.len()).map(|j| -(j as f64).sqrt()).collect();
    let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
    let mut skipped = 0;
    for _ in 0..200 {
        let q = [rng.gen::<f64>(), rng.gen::<f64>()];
        cluster_q_optimistic(&mix, &v, 4, 5.0, 0.0, &q, &mut a, None);
        cluster_q_optimistic(&back, &v, 4, 5.0, 0.0, &q, &mut b, None);
        assert_eq!(a, b);
        cluster_q_normalised(&mix, &v, 4, &q, &mut a);
        cluster_q_normalised(&back, &v, 4, &q, &mut b);
        assert_eq!(a, b);
        skipped += mix.for_each_kernel(&q, 1e-9 / mix.len() as f64, |_, _| {});
    }
    assert!(skipped > 0, "k = {}: the index was not used", mix.len());
}

/// A kernel cut κ (`kernel_cut`): at every step of a 4-D stream the winner and
/// the creation test are those of the full scan on the same mixture, and the
/// optimistic readout sums exactly the kernels at or above κ (checked against the
/// full scan's kernels).
#[test]
fn a_kernel_cut_keeps_the_winner_and_drops_only_kernels_below_it() {
    let (dim, m, cut, known) = (4usize, 3usize, 1e-3, 5.0);
    let mut p = MixtureParams::new(dim, m, vec![0.05f64 * 0.05; dim]);
    p.search = Search::Index;
    p.kernel_cut = Some(cut);
    let mut mix = Mixture::new(p.check().unwrap());
    let mut rng = rng_from_seed(77);
    let mut s = vec![0.5; dim];
    let (mut cut_something, mut created) = (0, 0);
    for t in 0..3000 {
        if t % 40 == 0 {
            s.iter_mut().for_each(|x| *x = rng.gen());
        }
        for x in s.iter_mut() {
            *x = (*x + rng.gen_range(-0.04..0.04f64)).clamp(0.0, 1.0);
        }
        let a = rng.gen_range(0..m);
        if !mix.is_empty() {
            let (w, c, _) = full_scan_of(&mix, &s, a);
            let st = mix.clone().assign(&s, a);
            assert_eq!((st.winner, st.created), (w, c), "step {t}");
        }
        if !mix.is_empty() && t % 5 == 0 {
            let mut full = mix.clone();
            full.set_search(Search::FullScan);
            assert_eq!(full.kernel_cut(), None, "the cut belongs to the index");
            let v: Vec<f64> = (0..mix.len()).map(|_| -100.0 * rng.gen::<f64>()).collect();
            let (mut q, mut w) = (vec![0.0; m], vec![0.0; m]);
            cluster_q_optimistic(&mix, &v, m, known, 0.0, &s, &mut q, Some(&mut w));
            let (mut q_ref, mut w_ref) = (vec![0.0; m], vec![0.0; m]);
            let mut below = 0;
            full.for_each_kernel(&s, 0.0, |j, g| {
                if g < cut {
                    below += 1;
                    return;
                }
                for b in 0..m {
                    let c = g * full.counts(j)[b].min(known);
                    q_ref[b] += c * v[j];
                    w_ref[b] += c;
                }
            });
            if below > 0 {
                cut_something += 1;
            }
            for b in 0..m {
                let q_ref = q_ref[b] / w_ref[b].max(known); // V_opt = 0
                assert!(
                    (w[b] - w_ref[b]).abs() <= 1e-12 * (1.0 + w_ref[b]),
                    "step {t}"
                );
                assert!(
                    (q[b] - q_ref).abs() <= 1e-9 * (1.0 + q_ref.abs()),
                    "step {t}"
                );
            }
        }
        if mix.observe(&s, a, 0.09).created {
            created += 1;
        }
    }
    assert!(
        created > 100,
        "{created} clusters: the stream must spread out"
    );
    assert!(cut_something > 0, "the cut never dropped a kernel");
}
