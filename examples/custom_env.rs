//! Bring your own environment: implement [`Environment`] and run the paper's
//! agent on it, without the CLI.
//!
//! The domain here is a 1-d corridor: the state is a position in [0, 10], two
//! actions move it by ±1 (plus a little noise from the environment's own seeded
//! stream), reaching 10 ends the episode. Run with
//! `cargo run --release --example custom_env`.

use emrl::agent::online_em::{OnlineEmAgent, OnlineEmParams};
use emrl::agent::Agent;
use emrl::env::{Bounds, EnvError, Environment, Outcome};
use emrl::seed::{rng_from_seed, Rng};
use rand_distr::{Distribution, Normal};

#[derive(Clone)]
struct Corridor {
    bounds: Bounds,
    state: Vec<f64>,
    steps: usize,
    rng: Rng,
}

impl Corridor {
    fn new() -> Self {
        Corridor {
            bounds: Bounds::new(vec![0.0], vec![10.0]),
            state: vec![0.0],
            steps: 0,
            rng: rng_from_seed(0),
        }
    }
}

impl Environment for Corridor {
    fn reset(&mut self, seed: Option<u64>) -> Vec<f64> {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
        }
        self.state = vec![0.0];
        self.steps = 0;
        self.state.clone()
    }

    fn step(&mut self, action: usize) -> Result<Outcome, EnvError> {
        if action >= 2 {
            return Err(EnvError::InvalidAction {
                action,
                num_actions: 2,
            });
        }
        let noise = Normal::new(0.0, 0.05)
            .expect("a valid standard deviation")
            .sample(&mut self.rng);
        let delta = if action == 1 { 1.0 } else { -1.0 };
        self.state[0] = (self.state[0] + delta + noise).clamp(0.0, 10.0);
        self.steps += 1;
        let terminated = self.state[0] >= 9.5;
        let truncated = !terminated && self.steps >= 200;
        Ok(Outcome {
            observation: self.state.clone(),
            reward: -1.0,
            terminated,
            truncated,
            success: terminated,
        })
    }

    fn num_actions(&self) -> usize {
        2
    }
    fn bounds(&self) -> &Bounds {
        &self.bounds
    }
    fn time_limit(&self) -> Option<usize> {
        Some(200)
    }
    fn state(&self) -> &[f64] {
        &self.state
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        if !self.bounds.contains(state) {
            return Err(EnvError::InvalidState {
                state: state.to_vec(),
                reason: "outside [0, 10]".into(),
            });
        }
        self.state = state.to_vec();
        Ok(())
    }
    fn name(&self) -> &str {
        "corridor"
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut env = Corridor::new();
    let params = OnlineEmParams::default();
    let mut agent = OnlineEmAgent::new(&params, env.bounds(), env.num_actions(), 7)?;
    for episode in 0..30 {
        let obs = env.reset(if episode == 0 { Some(1) } else { None });
        let mut action = agent.begin_episode(&obs)?;
        let (mut ret, mut steps) = (0.0, 0);
        loop {
            let out = env.step(action)?;
            ret += out.reward;
            steps += 1;
            match agent.step(out.reward, &out.observation, out.terminated, out.truncated)? {
                Some(next) => action = next,
                None => break,
            }
        }
        if episode % 5 == 4 {
            println!(
                "episode {:>2}: return {ret:>6.1} in {steps:>3} steps, {} clusters",
                episode + 1,
                agent.diagnostics().basis_size
            );
        }
    }
    Ok(())
}
