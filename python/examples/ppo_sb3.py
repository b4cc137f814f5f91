"""An outside learner: Stable-Baselines3's PPO, one policy shared by every module.

The usual road from a PettingZoo environment to a single-agent library: SuperSuit turns
``srmr.parallel_env`` into a vector env with one entry per module
(``pettingzoo_env_to_vec_env_v1``) and concatenates several copies of the robot
(``concat_vec_envs_v1``); PPO then trains one policy on every module's experience
(parameter sharing, as pooled GAPS shares one table). Each module observes its 8
neighbour cells (``observation_type="cells"``, moore2: ``MultiBinary(8)``) and gets the
robot's reward: the centre of mass's move East in each round, so a robot's episode sums
to its GAPS reward (cells East in T rounds).

The curve: every robot episode's reward (one entry per copy's episode, not one per
module), in the order the episodes ended, written as ``episode,reward`` with the seed's
settings in the header comments.

    pip install stable-baselines3 supersuit   # torch with it: see python/README.md
    python python/examples/ppo_sb3.py --episodes 3000 --seed 1 --out ppo-1.csv

Not in CI (torch is a 3 GB install here); the vector-env road it takes is
(``tests/test_conventions.py::test_supersuit_concat_vec_envs_steps_each_copy_exactly``).
"""

import argparse
import sys
import time

import numpy as np

import srmr


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--modules", type=int, default=6)
    p.add_argument("--steps", type=int, default=50, help="rounds per episode (T)")
    p.add_argument("--episodes", type=int, default=3000, help="robot episodes to train for")
    p.add_argument("--copies", type=int, default=8, help="robots stepped side by side")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per module")
    p.add_argument("--batch-size", type=int, default=512)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", default=None, help="the curve (CSV); default: stdout summary only")
    a = p.parse_args(argv)

    import supersuit as ss
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(a.threads)
    env = srmr.parallel_env(
        modules=a.modules, steps=a.steps, seed=a.seed, observation_type="cells"
    )
    n = env.max_num_agents
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, a.copies, num_cpus=0, base_class="stable_baselines3")

    def seed_copies(seed=None):
        """SuperSuit 3.11's SB3 wrapper hands seed() to its ConcatVecEnv, which has none
        (AttributeError when PPO seeds its env): seed the copies by a reset instead, copy
        i from seed + i; PPO's own reset then goes on with each copy's stream."""
        if seed is not None:
            vec.venv.reset(seed=seed)
        return [None] * vec.num_envs

    vec.seed = seed_copies

    class Curve(BaseCallback):
        """Each robot episode's reward: module 0's return in each copy (every module
        of a copy gets the same rewards and ends its episode in the same round)."""

        def __init__(self):
            super().__init__()
            self.ret = np.zeros(a.copies)
            self.rewards = []

        def _on_step(self) -> bool:
            r = self.locals["rewards"][::n]
            done = self.locals["dones"][::n]
            self.ret += r
            for i in np.flatnonzero(done):
                self.rewards.append(float(self.ret[i]))
                self.ret[i] = 0.0
            return len(self.rewards) < a.episodes

    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=a.n_steps,
        batch_size=a.batch_size,
        n_epochs=a.epochs,
        learning_rate=a.lr,
        ent_coef=a.ent_coef,
        gamma=a.gamma,
        seed=a.seed,
        device="cpu",
        verbose=0,
    )
    curve = Curve()
    t0 = time.time()
    # Enough timesteps (module-steps) for the episodes; the callback stops at them.
    budget = (a.episodes + 2 * a.copies) * a.steps * n
    model.learn(total_timesteps=budget, callback=curve)
    secs = time.time() - t0
    rewards = curve.rewards[: a.episodes]
    vec.close()

    blocks = [np.mean(rewards[i : i + 500]) for i in range(0, len(rewards), 500)]
    print(
        f"ppo seed {a.seed}: {len(rewards)} episodes of {n} modules in {secs:.0f} s; "
        "mean reward per 500: " + " ".join(f"{b:.2f}" for b in blocks),
        file=sys.stderr,
    )
    if a.out:
        import torch as _t
        import stable_baselines3 as _sb3

        with open(a.out, "w") as f:
            f.write(
                f"# ppo_sb3.py {' '.join(argv if argv is not None else sys.argv[1:])}\n"
                f"# stable-baselines3 {_sb3.__version__}, torch {_t.__version__}, "
                f"wall {secs:.1f} s\n"
                "episode,reward\n"
            )
            for k, r in enumerate(rewards):
                f.write(f"{k},{r!r}\n")


if __name__ == "__main__":
    main()
