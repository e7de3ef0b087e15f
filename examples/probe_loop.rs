//! Diagnosis (kept at this commit only): the last steps of cluster-rmax's timed-out
//! episodes on a robot map. `cargo run --release --example probe_loop -- FILE TRIAL METHOD_INDEX`.
use emrl::agent::cluster_rmax::{ClusterRmaxAgent, ClusterRmaxParams};
use emrl::agent::Agent;
use emrl::experiment::{setup, ExperimentSpec};
use emrl::seed::derive_seed;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let file = &args[1];
    let trial: usize = args[2].parse().unwrap();
    let text = std::fs::read_to_string(file).unwrap();
    let spec = ExperimentSpec::parse(file, &text).unwrap();
    let s = setup(&spec, file).unwrap();
    let seed = spec.seed;
    let id = spec.id.clone();
    let env_seed = derive_seed(seed, &[id.as_str().into(), trial.into(), "env".into()]);
    let agent_seed = derive_seed(seed, &[id.as_str().into(), trial.into(), "agent".into()]);
    let mut env = (s.make_env)(env_seed).unwrap();
    let t = spec.methods[args[3].parse::<usize>().unwrap()]
        .params
        .clone();
    let p: ClusterRmaxParams = toml::Value::Table(t).try_into().unwrap();
    let mut agent = ClusterRmaxAgent::new(&p, env.bounds(), env.num_actions(), agent_seed).unwrap();
    let mut q = vec![0.0; 8];
    let mut timeouts = 0;
    for ep in 1..=500 {
        let mut obs = env.reset(if ep == 1 { Some(env_seed) } else { None });
        let mut a = agent.begin_episode(&obs).unwrap();
        let mut traj = vec![];
        let mut n = 0;
        loop {
            agent.q_values(&obs, &mut q);
            traj.push((obs.clone(), a, q.clone()));
            let o = env.step(a).unwrap();
            n += 1;
            let tr = o.truncated || n >= 100;
            let next = agent
                .step(o.reward, &o.observation, o.terminated, tr)
                .unwrap();
            obs = o.observation;
            match next {
                Some(b) => a = b,
                None => break,
            }
        }
        if n >= 100 && ep > 400 {
            timeouts += 1;
            if timeouts <= 2 {
                println!("episode {ep}: timeout; last 12 steps");
                for (o, a, q) in traj.iter().rev().take(12).rev() {
                    let qs: Vec<String> = q.iter().map(|v| format!("{v:.1}")).collect();
                    println!("  ({:.2},{:.2}) a={a} q=[{}]", o[0], o[1], qs.join(" "));
                }
            }
        }
    }
    println!(
        "timeouts in 401..500: {timeouts}; k = {}",
        agent.mdp().len()
    );
}
