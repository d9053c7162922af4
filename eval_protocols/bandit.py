"""GE on a Gaussian bandit against exact Thompson sampling (the paper's Section 5.1).

With no hidden layer and the bandit's constant zero observation, GE's Q(a) is one bias b_a per
arm, its prior N(0, c^2) (c = ``prior_scale``, the fan-in is 1) and the reward noise ``sigma``
known, so the exact posterior of arm a is Gaussian and acting with theta ~ q is Thompson
sampling once q is that posterior. ``study`` measures how close online GE gets: the cumulative
regret of GE's seeds (seed i on bandit i, in lockstep) and of exact Thompson sampling with the
same prior on the same bandits, over ``horizon`` pulls.

``python -m eval_protocols.bandit OUT`` runs the study and writes its compact record (per run
the regret, per setting), which REPRODUCTION.md's bandit section is computed from.
"""

from __future__ import annotations

import argparse
import gzip
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

SIGMA, PRIOR_SCALE, HORIZON, RUNS, THOMPSON_RUNS_PER_BANDIT, ARMS = 1.0, 3.0, 300, 100, 10, 3
EXAMPLE_MEANS = (0.0, 0.5, 1.0)
SETTINGS = {
    # one Adam step of 1e-2 per pull from the 10th pull on: q lags the posterior
    "one small step per pull": ({"learning_rate": 1e-2, "learning_starts": 10}, 1),
    # three Adam steps of 0.1 per pull from the first: q keeps up with the posterior
    "three large steps per pull": ({"learning_rate": 0.1, "learning_starts": 1}, 3),
}
"""Name -> (GE config overrides, gradient steps per pull)."""
THOMPSON = "exact Thompson sampling"
BANDIT_FILE = Path(__file__).parent / "reference" / "bandit-thompson.json.gz"


def bandits(runs: int, fixed_means: Sequence[float] | None):
    """``runs`` bandits, bandit i reset with seed i (which draws its means unless fixed)."""
    import gymnasium as gym

    import ge_envs  # noqa: F401  (registers GaussianBandit-v0)

    kwargs = {"means": list(fixed_means)} if fixed_means else {"k": ARMS}
    envs = [gym.make("GaussianBandit-v0", sigma=SIGMA, **kwargs) for _ in range(runs)]
    obs = np.stack([env.reset(seed=seed)[0] for seed, env in enumerate(envs)])
    return envs, obs


def exact_thompson_regret(means: np.ndarray, horizon: int = HORIZON, seed: int = 0) -> np.ndarray:
    """Cumulative regret of exact Thompson sampling over ``horizon`` pulls, per row of ``means``.

    The prior N(0, PRIOR_SCALE^2) per arm and the known noise SIGMA give arm a the posterior
    N(total_a / SIGMA^2 / precision_a, 1 / precision_a), precision_a = n_a / SIGMA^2
    + 1 / PRIOR_SCALE^2.
    """
    rng = np.random.default_rng(seed)
    runs, arms = means.shape
    pulls, totals = np.zeros((runs, arms)), np.zeros((runs, arms))
    regret, rows = np.zeros(runs), np.arange(runs)
    for _ in range(horizon):
        precision = pulls / SIGMA**2 + 1 / PRIOR_SCALE**2
        arm = rng.normal(totals / SIGMA**2 / precision, precision**-0.5).argmax(axis=1)
        pulls[rows, arm] += 1
        totals[rows, arm] += rng.normal(means[rows, arm], SIGMA)
        regret += means.max(axis=1) - means[rows, arm]
    return regret


def ge_regret(
    setting: dict,
    steps_per_pull: int,
    fixed_means: Sequence[float] | None,
    runs: int = RUNS,
    horizon: int = HORIZON,
) -> tuple[np.ndarray, np.ndarray]:
    """GE's cumulative regret over ``horizon`` pulls, and q's std over the posterior's.

    Seeds 0..runs-1 train in lockstep, seed i on bandit i; the stds are per run and arm, at the
    end, over the exact posterior's.
    """
    from ge_agents import make_agent
    from ge_agents.config import softplus_inverse

    envs, obs = bandits(runs, fixed_means)
    config = {
        "hidden_sizes": (),
        "sigma": SIGMA,
        "prior_scale": PRIOR_SCALE,
        "rho": softplus_inverse(1.0),  # q's stds start at 1
        **setting,
    }
    agent = make_agent(
        "ge", envs[0].observation_space, envs[0].action_space, config, seed=list(range(runs))
    )
    pulls, regret = np.zeros((runs, ARMS)), np.zeros(runs)
    done = np.ones(runs, dtype=bool)
    for _ in range(horizon):
        arms = agent.act(obs)
        rewards = np.zeros(runs)
        for i, (env, arm) in enumerate(zip(envs, arms, strict=True)):
            _, rewards[i], _, _, info = env.step(int(arm))
            regret[i] += info["regret"]
            env.reset()
        pulls[np.arange(runs), arms] += 1
        agent.observe(obs, arms, rewards, obs, done, ~done)
        for _ in range(steps_per_pull):
            agent.update()
    stds = agent.online.params()[1][0]["bias_sigma"].detach().reshape(runs, ARMS).numpy()
    posterior_stds = (pulls / SIGMA**2 + 1 / PRIOR_SCALE**2) ** -0.5
    return regret, stds / posterior_stds


def bandit_means(runs: int, fixed_means: Sequence[float] | None) -> np.ndarray:
    """The arm means of the study's bandits, (runs, ARMS)."""
    return np.stack([env.unwrapped.means for env in bandits(runs, fixed_means)[0]])


def study(runs: int = RUNS) -> dict:
    """Regret per run of exact Thompson sampling and of GE in each of ``SETTINGS``.

    On the example means and on means drawn per bandit, as a JSON-ready record.
    """
    record = {
        "sigma": SIGMA,
        "prior_scale": PRIOR_SCALE,
        "horizon": HORIZON,
        "runs": runs,
        "thompson_runs_per_bandit": THOMPSON_RUNS_PER_BANDIT,
        "bandits": {},
    }
    for name, fixed in (("example means [0, 0.5, 1]", EXAMPLE_MEANS), ("means ~ N(0, 1)", None)):
        means = bandit_means(runs, fixed)
        thompson = exact_thompson_regret(np.repeat(means, THOMPSON_RUNS_PER_BANDIT, axis=0))
        entry = {THOMPSON: {"regret": thompson.round(6).tolist()}}
        for setting, (config, steps) in SETTINGS.items():
            regret, widths = ge_regret(config, steps, fixed, runs)
            entry[f"GE, {setting}"] = {
                "regret": regret.round(6).tolist(),
                "width_ratio_median": round(float(np.median(widths)), 6),
            }
        record["bandits"][name] = entry
    return record


def write(record: dict, path: Path) -> None:
    """Write a study's record as gzipped JSON (the same bytes for the same record)."""
    data = json.dumps(record, separators=(",", ":")).encode()
    Path(path).write_bytes(gzip.compress(data, mtime=0))


def read(path: Path = BANDIT_FILE) -> dict:
    """A study's record, by default the shipped one."""
    return json.loads(gzip.decompress(Path(path).read_bytes()))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study and write its record."""
    parser = argparse.ArgumentParser(prog="python -m eval_protocols.bandit", description=__doc__)
    parser.add_argument("out", type=Path, nargs="?", default=BANDIT_FILE, help="the record")
    parser.add_argument("--runs", type=int, default=RUNS, help=f"GE seeds (default {RUNS})")
    args = parser.parse_args(argv)
    write(study(args.runs), args.out)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
