"""The cross-entropy method on a small policy over SailboatVectorEnv's observation, NumPy only,
compared with the built-in autopilot on the same held-out winds and targets.

    .venv/bin/python tools/train_cem.py --out runs/cem                      # the documented run
    .venv/bin/python tools/train_cem.py --iterations 2 --population 4 --episodes 2 --eval-episodes 8 --out /tmp/cem
    .venv/bin/python tools/train_cem.py --evaluate docs/results/cem_seed0.json --out runs/cem_eval0

The policy is mirror-symmetric: the observation is turned so that the apparent wind comes
from port (side s = +1) or starboard (s = -1) alike, a linear map with tanh gives the
(rudder, sail) action in that frame, and s turns it back. Each iteration evaluates
``--population`` parameter vectors drawn from a diagonal Gaussian on ``--episodes`` episodes
each (the same episodes for every candidate: common random numbers), all in one vector env,
and refits the Gaussian to the best ``--elite`` fraction by return.

Writes OUT/cem.json (per iteration: arrival rate, mean arrival time and mean return of the
population's episodes, wall time; the final held-out comparison) and OUT/learning_curve.png.
``--evaluate CEM_JSON`` trains nothing: it sails a stored policy and the autopilot (as it is now)
on that run's held-out episodes and writes OUT/evaluation.json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

N_FEATURES = 13


def features(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror-canonical features (B, N_FEATURES) of observations (B, 11), and the side s (B,)."""
    aws, awa, u, v, r, heel, heel_rate, dist, bearing, rudder, sail = obs[:, :11].T.astype(np.float64)
    s = np.where(awa >= 0.0, 1.0, -1.0)
    a = s * awa
    b = s * bearing
    f = np.stack([np.ones_like(aws), a / math.pi, np.cos(a), aws / 10.0, u / 5.0, s * v / 5.0, s * r,
                  s * heel, s * heel_rate, np.sin(b), np.cos(b), s * rudder / (math.pi / 4.0),
                  s * sail / (math.pi / 2.0)], axis=1)
    return f, s


def act(theta: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Actions (B, 2) of parameters theta (B, 2 * N_FEATURES), one row per environment."""
    f, s = features(obs)
    w = theta.reshape(-1, 2, N_FEATURES)
    return (np.tanh(np.einsum("bkf,bf->bk", w, f)) * s[:, None]).astype(np.float32)


def run_episodes(env, theta: np.ndarray, seeds: list[int]) -> dict:
    """One episode per environment (theta row i in environment i, seeded seeds[i]).

    Returns arrays (N,): return, arrived (bool), failed (capsized or non-finite), time s.
    """
    from taichi_sail.engines.api import ARRIVED

    n = env.num_envs
    obs, _ = env.reset(seed=seeds)
    ret = np.zeros(n)
    done = np.zeros(n, dtype=bool)
    arrived = np.zeros(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    t_end = np.full(n, np.nan)
    while not done.all():
        obs, reward, term, trunc, info = env.step(act(theta, obs))
        live = ~done
        ret[live] += reward[live]
        end = live & (term | trunc)
        arrived |= end & (info["status"] == ARRIVED)
        failed |= end & term & (info["status"] != ARRIVED)
        t_end[end] = info["episode_time_s"][end]
        done |= end
    return {"return": ret, "arrived": arrived, "failed": failed, "time": t_end}


def autopilot_episodes(config, seeds: list[int]) -> dict:
    """The built-in autopilot on the episodes ``SailboatEnv`` would draw with these seeds."""
    from gymnasium.utils import seeding

    from taichi_sail.analysis.polar import autopilot_angles
    from taichi_sail.engines.api import ARRIVED, CAPSIZED, NONFINITE, EnsembleSetup
    from taichi_sail.engines.taichi_engine import TaichiEnsemble
    from taichi_sail.envs import draw_episode

    eps = [draw_episode(seeding.np_random(s)[0], config) for s in seeds]
    setup = EnsembleSetup.build(len(eps), [e.design for e in eps], [e.wind for e in eps],
                                randoms=np.stack([e.randoms for e in eps]), dt=config.dt)
    ens = TaichiEnsemble(setup)
    ens.set_polar_angles(autopilot_angles(setup.unique_designs, lambda s: TaichiEnsemble(s), dt=config.dt))
    ens.set_autopilot(True, np.array([e.target[0] for e in eps]), np.array([e.target[1] for e in eps]),
                      config.arrival_radius)
    ens.advance(config.max_episode_steps * config.substeps)
    status, stop = ens.get("status"), ens.get("stop_time")
    arrived = status == ARRIVED
    return {"arrived": arrived, "failed": (status == CAPSIZED) | (status == NONFINITE),
            "time": np.where(arrived, stop, np.nan)}


def summary(res: dict) -> dict:
    arrived = res["arrived"]
    return {"arrival_rate": float(arrived.mean()), "failure_rate": float(res["failed"].mean()),
            "mean_arrival_time_s": float(np.nanmean(res["time"][arrived])) if arrived.any() else None,
            **({"mean_return": float(res["return"].mean())} if "return" in res else {})}


def plot(history: list[dict], reference: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iteration"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(it, [100 * h["population"]["arrival_rate"] for h in history], label="population's episodes")
    ax[0].plot(it, [100 * h["mean_policy"]["arrival_rate"] for h in history], label="mean policy")
    ax[0].axhline(100 * reference["arrival_rate"], color="k", ls="--", label="autopilot (held-out)")
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("arrived, %")
    ax[0].legend(fontsize=8)
    ax[1].plot(it, [h["mean_policy"]["mean_arrival_time_s"] or np.nan for h in history], label="mean policy")
    ax[1].axhline(reference["mean_arrival_time_s"] or np.nan, color="k", ls="--", label="autopilot (held-out)")
    ax[1].set_xlabel("iteration")
    ax[1].set_ylabel("mean arrival time, s")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def held_out_comparison(theta: np.ndarray, seed: int, episodes: int, max_episode_seconds: float) -> dict:
    """The policy ``theta`` and the autopilot on the held-out episodes of training seed ``seed``."""
    from taichi_sail.envs import SailboatVectorEnv

    env = SailboatVectorEnv(num_envs=episodes, max_episode_seconds=max_episode_seconds)
    seeds = [10**9 + seed * 10**6 + i for i in range(episodes)]  # apart from every training and check episode
    policy = summary(run_episodes(env, np.tile(theta, (episodes, 1)), seeds))
    autopilot = summary(autopilot_episodes(env.config, seeds))
    return {"policy": policy, "autopilot": autopilot,
            "policy_over_autopilot_arrival": policy["arrival_rate"] / max(autopilot["arrival_rate"], 1e-12)}


def evaluate_stored(report: dict, path: Path, out: Path) -> int:
    """``report``: the cem.json read from ``path``; writes OUT/evaluation.json."""
    options = report["options"]
    held_out = held_out_comparison(np.asarray(report["policy_parameters"]), options["seed"],
                                   options["eval_episodes"], options["max_episode_seconds"])
    (out / "evaluation.json").write_text(json.dumps({"policy_file": str(path), "held_out": held_out}, indent=1))
    print(json.dumps(held_out, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--population", type=int, default=40, help="parameter vectors per iteration")
    ap.add_argument("--episodes", type=int, default=12, help="episodes per parameter vector")
    ap.add_argument("--elite", type=float, default=0.2, help="fraction kept to refit the Gaussian")
    ap.add_argument("--init-std", type=float, default=0.5)
    ap.add_argument("--min-std", type=float, default=0.05)
    ap.add_argument("--eval-episodes", type=int, default=1000, help="held-out episodes, policy and autopilot")
    ap.add_argument("--check-episodes", type=int, default=128, help="episodes of the mean policy per iteration")
    ap.add_argument("--max-episode-seconds", type=float, default=200.0, help="time limit of the held-out episodes")
    ap.add_argument("--train-seconds", type=float, default=120.0, help="time limit of the training episodes")
    ap.add_argument("--minutes", type=float, default=20.0, help="stop training after this wall time")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--evaluate", metavar="CEM_JSON",
                    help="no training: the stored policy of a cem.json and the autopilot on its held-out episodes")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    for name in ("iterations", "population", "episodes", "eval_episodes", "check_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: {getattr(args, name)} is not accepted; expected a positive integer")
    if not 0.0 < args.elite <= 1.0:
        ap.error(f"--elite: {args.elite} is not accepted; expected a fraction in (0, 1]")
    out = Path(args.out)
    if args.evaluate:
        stored = Path(args.evaluate)
        try:
            report = json.loads(stored.read_text())
            for key in ("seed", "eval_episodes", "max_episode_seconds"):
                report["options"][key]
            report["policy_parameters"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            ap.error(f"--evaluate: {args.evaluate} is not accepted ({e!r}); expected a cem.json written by this tool")
        out.mkdir(parents=True, exist_ok=True)
        return evaluate_stored(report, stored, out)
    out.mkdir(parents=True, exist_ok=True)

    from taichi_sail.envs import SailboatVectorEnv

    options = {"max_episode_seconds": args.max_episode_seconds}
    n_train = args.population * args.episodes
    train_env = SailboatVectorEnv(num_envs=n_train, max_episode_seconds=args.train_seconds)
    check_env = SailboatVectorEnv(num_envs=args.check_episodes, **options)
    rng = np.random.default_rng(args.seed)
    dim = 2 * N_FEATURES
    mean, std = np.zeros(dim), np.full(dim, args.init_std)
    n_elite = max(1, int(round(args.elite * args.population)))
    start = time.perf_counter()
    history = []
    for it in range(args.iterations):
        thetas = mean + std * rng.standard_normal((args.population, dim))
        base = 10**6 * (args.seed + 1) + it * args.episodes  # training episodes never repeat the held-out ones
        seeds = [base + j for _ in range(args.population) for j in range(args.episodes)]
        res = run_episodes(train_env, np.repeat(thetas, args.episodes, axis=0), seeds)
        score = res["return"].reshape(args.population, args.episodes).mean(axis=1)
        elite = thetas[np.argsort(score)[-n_elite:]]
        mean, std = elite.mean(axis=0), np.maximum(elite.std(axis=0), args.min_std)
        check_seeds = [5 * 10**8 + args.seed * 10**6 + i for i in range(args.check_episodes)]
        check = run_episodes(check_env, np.tile(mean, (args.check_episodes, 1)), check_seeds)
        history.append({"iteration": it, "wall_s": time.perf_counter() - start, "population": summary(res),
                        "mean_policy": summary(check), "best_candidate_return": float(score.max())})
        h = history[-1]
        print(f"iteration {it}: population arrived {h['population']['arrival_rate']:.1%}, mean policy arrived "
              f"{h['mean_policy']['arrival_rate']:.1%} (mean time {h['mean_policy']['mean_arrival_time_s']}), "
              f"wall {h['wall_s']:.0f} s", file=sys.stderr)
        if time.perf_counter() - start > 60.0 * args.minutes:
            break
    train_wall = time.perf_counter() - start
    held_out = held_out_comparison(mean, args.seed, args.eval_episodes, args.max_episode_seconds)
    report = {"options": vars(args), "env_options": options, "training_wall_s": train_wall,
              "iterations": history, "held_out": held_out, "policy_parameters": mean.tolist()}
    (out / "cem.json").write_text(json.dumps(report, indent=1))
    plot(history, held_out["autopilot"], out / "learning_curve.png")
    print(json.dumps(report["held_out"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
