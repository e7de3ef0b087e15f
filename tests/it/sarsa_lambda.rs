//! Sarsa(λ) with replacing traces over tile coding: the update checked by hand on a
//! two-state case (terminal and truncated endings), against a dense reference
//! implementation of the §12.7 box on Mountain Car, the live traces bounded
//! independently of the number of tiles, and learning on Mountain Car.

use emrl::agent::run_episode;
use emrl::agent::{Agent, SarsaLambdaAgent, SarsaLambdaParams};
use emrl::env::mountain_car::Variant;
use emrl::env::TimeLimit;
use emrl::env::{Bounds, Environment, MountainCar, MountainCarParams};
use emrl::features::{TileCoding, TileCodingParams};
use emrl::schedule::Geometric;

/// Two states, A = 0.5 (tile 0) and B = 1.5 (tile 1): one tiling of 2 tiles over [0, 2].
fn two_states(num_actions: usize) -> SarsaLambdaAgent {
    let p = SarsaLambdaParams {
        tiles: TileCodingParams {
            tilings: 1,
            tiles: vec![2],
            ..Default::default()
        },
        alpha: 0.5,
        lambda: 0.5,
        gamma: 0.9,
        epsilon: Geometric::constant(0.0),
        trace_min: 0.0,
    };
    SarsaLambdaAgent::new(&p, &Bounds::new(vec![0.0], vec![2.0]), num_actions, 7).unwrap()
}

const A: [f64; 1] = [0.5];
const B: [f64; 1] = [1.5];

fn close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-12, "{a} vs {b}");
}

#[test]
fn replacing_traces_by_hand_two_states_terminal() {
    // One action (Sarsa = TD(λ) on the action values), α = 0.5 (T = 1), λ = 0.5, γ = 0.9:
    // A →(−1) B →(−1) A →(−2) terminal.
    let mut ag = two_states(1);
    assert_eq!(ag.step_size(), 0.5);
    assert_eq!(ag.begin_episode(&A).unwrap(), 0);
    // δ₁ = −1 − 0 + 0.9·0 = −1; z_A = 1; w_A = −0.5; z_A ← 0.45.
    assert_eq!(ag.step(-1.0, &B, false, false).unwrap(), Some(0));
    close(ag.weights()[0], -0.5);
    close(ag.weights()[1], 0.0);
    close(ag.traces()[0], 0.45);
    // δ₂ = −1 − w_B + 0.9 w_A = −1.45; z_B = 1;
    // w_A = −0.5 + 0.5·(−1.45)·0.45 = −0.82625, w_B = −0.725; z ← (0.2025, 0.45).
    assert_eq!(ag.step(-1.0, &A, false, false).unwrap(), Some(0));
    close(ag.weights()[0], -0.82625);
    close(ag.weights()[1], -0.725);
    close(ag.traces()[0], 0.2025);
    close(ag.traces()[1], 0.45);
    // Terminal: δ₃ = −2 − w_A = −1.17375 (no bootstrap); z_A replaced by 1 (accumulating
    // traces would give 1.2025): w_A = −0.82625 − 0.586875 = −1.413125,
    // w_B = −0.725 + 0.5·(−1.17375)·0.45 = −0.98909375.
    assert_eq!(ag.step(-2.0, &B, true, false).unwrap(), None);
    close(ag.weights()[0], -1.413125);
    close(ag.weights()[1], -0.98909375);
    // The traces are reset with the episode.
    assert_eq!(ag.live_traces(), 0);
    assert!(ag.traces().iter().all(|z| *z == 0.0));
}

#[test]
fn truncation_bootstraps_from_the_next_state_then_resets_traces() {
    let mut ag = two_states(1);
    ag.begin_episode(&A).unwrap();
    ag.step(-1.0, &B, false, false).unwrap();
    ag.step(-1.0, &A, false, false).unwrap();
    // As above, but the third step is cut by the time limit at B: it bootstraps,
    // δ₃ = −2 − w_A + 0.9 w_B = −2 + 0.82625 − 0.6525 = −1.82625,
    // w_A = −0.82625 + 0.5 δ₃ = −1.739375, w_B = −0.725 + 0.5 δ₃ · 0.45 = −1.13590625.
    assert_eq!(ag.step(-2.0, &B, false, true).unwrap(), None);
    close(ag.weights()[0], -1.739375);
    close(ag.weights()[1], -1.13590625);
    assert_eq!(ag.live_traces(), 0);
    assert!(ag.traces().iter().all(|z| *z == 0.0));
    // The next episode starts without traces: its first update touches only F(S, A).
    let before = ag.weights().to_vec();
    ag.begin_episode(&B).unwrap();
    ag.step(0.0, &B, true, false).unwrap();
    // δ = 0 − w_B = 1.13590625 → w_B += 0.5 δ; w_A unchanged.
    close(ag.weights()[0], before[0]);
    close(ag.weights()[1], before[1] + 0.5 * (0.0 - before[1]));
    // And a step after the end is refused.
    assert!(ag.step(0.0, &A, false, false).is_err());
}

#[test]
fn truncation_bootstraps_from_the_greedy_action_at_the_next_state() {
    // Two actions. Episode 1: A, first action a (a random tie), terminal with −1 →
    // w(A, a) = −0.5. Episode 2: A again; now the other action b is greedy (0 > −0.5),
    // terminal with −3 → w(A, b) = −1.5. So Q(A, ·) has its maximum −0.5 at a.
    let mut ag = two_states(2);
    let block = 2;
    let a = ag.begin_episode(&A).unwrap();
    ag.step(-1.0, &A, true, false).unwrap();
    let b = ag.begin_episode(&A).unwrap();
    assert_eq!(b, 1 - a, "the untried action is greedy");
    ag.step(-3.0, &A, true, false).unwrap();
    close(ag.weights()[a * block], -0.5);
    close(ag.weights()[b * block], -1.5);
    // Episode 3: from B (both actions tie at 0) to A, cut by the time limit: the update
    // bootstraps from A and the action chosen there (a, Q = −0.5):
    // δ = −1 − 0 + 0.9·(−0.5) = −1.45, so w(B, c) = −0.725 (without the bootstrap: −0.5).
    let c = ag.begin_episode(&B).unwrap();
    assert_eq!(ag.step(-1.0, &A, false, true).unwrap(), None);
    close(ag.weights()[c * block + 1], -0.725);
    close(ag.weights()[(1 - c) * block + 1], 0.0);
    // The same transition ending at a terminal A does not bootstrap: δ = −1.
    let mut ag2 = two_states(2);
    let a2 = ag2.begin_episode(&A).unwrap();
    ag2.step(-1.0, &A, true, false).unwrap();
    let b2 = ag2.begin_episode(&A).unwrap();
    ag2.step(-3.0, &A, true, false).unwrap();
    assert_eq!(b2, 1 - a2);
    let c2 = ag2.begin_episode(&B).unwrap();
    ag2.step(-1.0, &A, true, false).unwrap();
    close(ag2.weights()[c2 * block + 1], -0.5);
}

/// The §12.7 box with dense vectors, replacing traces, no trace cut-off, driven by the
/// actions the agent took.
struct DenseReference {
    coding: TileCoding,
    w: Vec<f64>,
    z: Vec<f64>,
    step: f64,
    gamma: f64,
    lambda: f64,
}

impl DenseReference {
    fn q(&self, s: &[f64], a: usize) -> f64 {
        let mut idx = vec![0; self.coding.tilings()];
        self.coding.active(s, a, &mut idx);
        idx.iter().map(|&i| self.w[i]).sum()
    }
    fn update(&mut self, s: &[f64], a: usize, r: f64, next: Option<(&[f64], usize)>) {
        let mut idx = vec![0; self.coding.tilings()];
        self.coding.active(s, a, &mut idx);
        let mut delta = r;
        for &i in &idx {
            delta -= self.w[i];
            self.z[i] = 1.0;
        }
        if let Some((s2, a2)) = next {
            delta += self.gamma * self.q(s2, a2);
        }
        for i in 0..self.w.len() {
            self.w[i] += self.step * delta * self.z[i];
            self.z[i] *= self.gamma * self.lambda;
        }
    }
}

fn mountain_car_params() -> SarsaLambdaParams {
    SarsaLambdaParams {
        tiles: TileCodingParams {
            low: Some(vec![-1.2, -0.07]),
            high: Some(vec![0.5, 0.07]),
            ..Default::default()
        },
        ..Default::default()
    }
}

#[test]
fn sparse_traces_agree_with_a_dense_reference_on_mountain_car() {
    let mut env = MountainCar::new(&MountainCarParams {
        variant: Variant::RlGlue,
        time_limit: Some(300),
    })
    .unwrap();
    let p = SarsaLambdaParams {
        trace_min: 0.0,
        epsilon: Geometric::constant(0.05),
        ..mountain_car_params()
    };
    let mut ag = SarsaLambdaAgent::new(&p, env.bounds(), 3, 3).unwrap();
    let mut reference = DenseReference {
        coding: ag.coding().clone(),
        w: vec![0.0; ag.coding().num_features()],
        z: vec![0.0; ag.coding().num_features()],
        step: ag.step_size(),
        gamma: 1.0,
        lambda: 0.9,
    };
    let mut ends = (0, 0);
    for ep in 0..6 {
        let mut s = env.reset((ep == 0).then_some(9));
        reference.z.iter_mut().for_each(|z| *z = 0.0);
        let mut a = ag.begin_episode(&s).unwrap();
        loop {
            let o = env.step(a).unwrap();
            // The agent's A' at a truncation is chosen but not returned: a clone (same
            // random stream) told that the episode goes on returns it.
            let probe = o.truncated.then(|| {
                let mut c = ag.clone();
                c.step(o.reward, &o.observation, o.terminated, false)
                    .unwrap()
                    .unwrap()
            });
            let next = ag
                .step(o.reward, &o.observation, o.terminated, o.truncated)
                .unwrap();
            let boot = if o.terminated { None } else { next.or(probe) };
            reference.update(&s, a, o.reward, boot.map(|b| (&o.observation[..], b)));
            let d = max_diff(&reference.w, ag.weights());
            assert!(d <= 1e-9, "episode {ep}: weights differ by {d}");
            match next {
                Some(n) => {
                    a = n;
                    s = o.observation;
                }
                None => {
                    if o.terminated {
                        ends.0 += 1;
                    } else {
                        ends.1 += 1;
                    }
                    break;
                }
            }
        }
    }
    assert!(ends.1 >= 1, "the test should see truncations too: {ends:?}");
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn live_traces_are_bounded_whatever_the_number_of_tiles() {
    // 8 tilings of 300 × 300 tiles (2.2 million features): a step touches the live traces
    // only, at most T · ⌈ln(trace_min)/ln(γλ)⌉ = 8 · 88 of them.
    let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
    let p = SarsaLambdaParams {
        tiles: TileCodingParams {
            tiles: vec![300],
            ..mountain_car_params().tiles
        },
        epsilon: Geometric::constant(0.1),
        ..mountain_car_params()
    };
    let mut ag = SarsaLambdaAgent::new(&p, env.bounds(), 3, 1).unwrap();
    assert_eq!(ag.coding().num_features(), 3 * 8 * 301 * 301);
    let bound = 8 * ((1e-4f64).ln() / 0.9f64.ln()).ceil() as usize;
    let mut worst = 0;
    let mut s = env.reset(Some(2));
    let mut a = ag.begin_episode(&s).unwrap();
    for _ in 0..3000 {
        let o = env.step(a).unwrap();
        match ag
            .step(o.reward, &o.observation, o.terminated, o.truncated)
            .unwrap()
        {
            Some(n) => {
                a = n;
                s = o.observation;
            }
            None => {
                s = env.reset(None);
                a = ag.begin_episode(&s).unwrap();
            }
        }
        worst = worst.max(ag.live_traces());
        assert!(ag.live_traces() <= bound, "{} > {bound}", ag.live_traces());
    }
    let _ = s;
    // The cut-off is what bounds them: the fine tiling keeps many traces alive.
    assert!(worst > 100, "{worst}");
}

#[test]
fn learns_mountain_car_in_60_episodes_on_4_seeds() {
    // The canonical settings; RL-Glue dynamics, random motionless starts, 1000-step limit.
    for seed in 0..4u64 {
        let mut env = MountainCar::new(&MountainCarParams::default()).unwrap();
        let mut ag = SarsaLambdaAgent::new(&mountain_car_params(), env.bounds(), 3, seed).unwrap();
        let mut goals = 0;
        for ep in 0..60 {
            let mut capped = TimeLimit::new(&mut env, 1000);
            let r = run_episode(&mut ag, &mut capped, (ep == 0).then_some(100 + seed)).unwrap();
            if ep >= 40 && r.terminated {
                goals += 1;
            }
        }
        assert!(
            goals >= 18,
            "seed {seed}: {goals} of episodes 41–60 reached the goal"
        );
    }
}
