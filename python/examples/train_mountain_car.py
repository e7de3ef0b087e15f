"""Train emrl's online-EM agent on Gymnasium's MountainCar-v0, save it, load it back
and evaluate its greedy policy; then the same on emrl's Puddle World, with a frame.

    python python/examples/train_mountain_car.py [--episodes N] [--out DIR]

The saved files are the CLI's format: `emrl evaluate --agent DIR/mountain-car.json
--episodes 20` reads them too.
"""

import argparse
import pathlib

import gymnasium as gym
import numpy as np

import emrl


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="python-example-out")
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(exist_ok=True)

    env = gym.make("MountainCar-v0")
    # the defaults learn the 200-step Gymnasium variant (docs/python.md)
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=args.seed)
    history = emrl.train(agent, env, episodes=args.episodes, seed=args.seed)
    for e in history[:: max(1, args.episodes // 10)]:
        print(f"episode return {e['return']:7.1f}  steps {e['steps']:4d}  goal {e['terminated']}")
    print("clusters:", agent.diagnostics()["basis_size"])
    obs, _ = env.reset(seed=1)
    print("Q at the start:", agent.q_values(obs))

    path = out / "mountain-car.json"
    agent.save(path)
    greedy = emrl.load(path)
    ev = emrl.evaluate(greedy, env, episodes=20, seed=7)
    print(f"greedy policy: mean return {np.mean([e['return'] for e in ev]):.1f}, "
          f"goal rate {np.mean([e['terminated'] for e in ev]):.2f}  (saved to {path})")

    # emrl's own domains are Gymnasium environments too
    env = gym.make("emrl/PuddleWorld-v0", render_mode="rgb_array")
    agent = emrl.OnlineEM(env.observation_space, env.action_space, seed=args.seed)
    history = emrl.train(agent, env, episodes=30, seed=args.seed)
    print(f"puddle world: last 5 returns {[round(e['return'], 1) for e in history[-5:]]}")
    frame = env.render()
    np.save(out / "puddle-frame.npy", frame)
    print(f"a {frame.shape} frame saved to {out / 'puddle-frame.npy'}")


if __name__ == "__main__":
    main()
