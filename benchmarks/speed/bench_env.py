"""Environment steps per second of ``sandsim/Shaping-v0`` (issue 14), and the simulator parity check.

Random actions (``action_space.sample()``, seeded) and ``reset`` whenever an episode ends (vector
envs reset themselves, next-step autoreset), so resets are part of the rate as in training:

* push model, ``+task=letter init=blob1`` (50-sweep episodes): one environment, ``make_vec`` sync
  with 2 and async with 2 workers (one process each), ``--push-steps`` steps each after a warm-up;
  then where one environment's time goes (EMD, push, reset, the rest);
* simulator, ``+task=gather``, ``volume_m3=--sim-volume`` (default 3e-4: 2750 particles),
  ``--sim-steps`` sweeps per environment: one environment, and async with 2 workers (spawned
  processes, each starting its own Taichi runtime); the reset (spawn + settle) is timed apart.

``--replay`` instead counts, over 48 push-model episodes (4 task/init pairs x the 4 planners x 3
seeds), those whose EMD sequence through the environment is the CLI's exactly, with and without
what makes it exact (``env=``, :class:`sandsim.envs.PlannedAction`).

``--parity`` instead runs ``python -m sandsim +task=gather planner=ours seed=S sweeps=N backend=sim``
(the default volume, 1 litre) and the same episode through the environment with
``PlannerPolicy("ours", seed=S)``, and prints both EMD sequences.

Usage::

    .venv/bin/python benchmarks/speed/bench_env.py [--push-steps 4000] [--sim-steps 4] [--no-sim]
    .venv/bin/python benchmarks/speed/bench_env.py --parity [--parity-sweeps 3] [--parity-seed 0]
    .venv/bin/python benchmarks/speed/bench_env.py --replay [--replay-seeds 3]

The machine and its load (``os.getloadavg`` before and after every measurement) are printed.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYTHONPATH", str(ROOT))  # spawned workers import this checkout too

import gymnasium as gym  # noqa: E402

import sandsim.envs as envs_mod  # noqa: E402
from sandsim.envs import ENV_ID, PlannerPolicy  # noqa: E402


def load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{os.cpu_count()} cores ({cpu}), {mem:.0f} GiB, Python {platform.python_version()}, gymnasium {gym.__version__}"


def _cpu_s(pids) -> float:
    """User + system CPU seconds of processes ``pids`` so far (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        fields = open(f"/proc/{pid}/stat", encoding="utf-8").read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def rate_single(env, steps: int, seed: int = 0) -> tuple[float, float]:
    """``(steps per wall second, CPU ms per step)`` of one environment in this process."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0), 1e3 * (time.process_time() - c0) / steps


def rate_vector(venv, steps: int, seed: int = 0) -> tuple[float, float]:
    """``(environment steps per wall second, CPU ms per environment step)``, the CPU time of this
    process and of the workers (async) together."""
    venv.reset(seed=seed)
    venv.action_space.seed(seed)
    batches = [venv.action_space.sample() for _ in range(max(2, steps // venv.num_envs))]
    venv.step(batches[0])  # warm-up
    pids = [p.pid for p in getattr(venv, "processes", [])]
    t0, c0, w0 = time.perf_counter(), time.process_time(), _cpu_s(pids)
    for a in batches[1:]:
        venv.step(a)
    n = (len(batches) - 1) * venv.num_envs
    cpu = time.process_time() - c0 + _cpu_s(pids) - w0
    return n / (time.perf_counter() - t0), 1e3 * cpu / n


def row(name: str, value: float, before: str, unit: str = "steps/s", cpu_ms: float | None = None,
        cores: int = 1) -> None:
    """A table row; with ``cpu_ms``, also the rate ``cores`` idle cores would give (1000 cores / cpu_ms)."""
    text = f"{value:,.0f}" if unit == "steps/s" and value >= 100 else f"{value:.2f}"
    cpu = " | - | -" if cpu_ms is None else f" | {cpu_ms:.3f} | {1000 * cores / cpu_ms:,.0f} ({cores} core{'s' * (cores > 1)})"
    print(f"| {name} | {text} {unit}{cpu} | {before} -> {load()} |", flush=True)


def push_model(steps: int) -> None:
    kw = dict(task="letter", backend="push_model")
    print("\n| push model, +task=letter init=blob1 | rate | CPU ms per step | steps/s with idle cores "
          "| load average (1/5/15 min) before -> after |")
    print("|---|---|---|---|---|")
    env = gym.make(ENV_ID, **kw)
    rate_single(env, 200)  # warm-up (imports, POT)
    before = load()
    r, c = rate_single(env, steps)
    row("1 environment, in process", r, before, cpu_ms=c)
    for mode in ("sync", "async"):
        venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, **kw)
        try:
            rate_vector(venv, 200)
            before = load()
            r, c = rate_vector(venv, steps)
            row(f"make_vec {mode}, 2 environments", r, before, cpu_ms=c, cores=2 if mode == "async" else 1)
        finally:
            venv.close()
    breakdown(env, steps)


def breakdown(env, steps: int) -> None:
    """Where one push-model environment's time goes: the building blocks it calls, timed in place."""
    import sandsim.world.backends.push_model as push_world

    parts = {"measure": "EMD + IoU (sandsim.experiment.episode.measure; also each reset's initial EMD)",
             "push": "push model (planners.push)", "build": "reset: build(cfg)",
             "start_episode": "reset: start_episode (lay out the init, draw the target)"}
    spent = dict.fromkeys(parts, 0.0)

    def timed(fn, key):
        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t
        return wrapper

    modules = {"measure": envs_mod, "build": envs_mod, "start_episode": envs_mod, "push": push_world}
    saved = {n: getattr(m, n) for n, m in modules.items()}
    for n, m in modules.items():
        setattr(m, n, timed(saved[n], n))
    try:
        env.reset(seed=1)
        spent.update(dict.fromkeys(parts, 0.0))
        env.action_space.seed(1)
        actions = [env.action_space.sample() for _ in range(steps)]
        resets = 0
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
                resets += 1
        total = time.perf_counter() - t0
    finally:
        for n, m in modules.items():
            setattr(m, n, saved[n])
    print(f"\nOne push-model environment, {steps} steps ({resets} resets): {1e3 * total / steps:.3f} ms per step")
    print("\n| part | ms per step | share |\n|---|---|---|")
    rest = total - sum(spent.values())
    for k, v in [*((parts[n], v) for n, v in spent.items()), ("the rest (action checks, observation, info, wrappers)", rest)]:
        print(f"| {k} | {1e3 * v / steps:.3f} | {100 * v / total:.0f} % |")


def simulator(steps: int, volume: float) -> None:
    kw = dict(task="gather", backend="sim", volume_m3=volume, sweeps=steps)
    print(f"\n| simulator, +task=gather, volume_m3={volume:g}, {steps} sweeps | rate or time | CPU ms per step "
          "| steps/s with idle cores | load before -> after |")
    print("|---|---|---|---|---|")
    before = load()
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", vector_kwargs={"context": "spawn"}, **kw)
    try:
        t = time.perf_counter()
        venv.reset(seed=0)
        row("async, 2 workers: first reset (process start, Taichi, spawn, settle)", time.perf_counter() - t, before, "s")
        venv.action_space.seed(0)
        pids = [p.pid for p in venv.processes]
        before = load()
        t, c0, w0 = time.perf_counter(), time.process_time(), _cpu_s(pids)
        for _ in range(steps - 1):
            venv.step(venv.action_space.sample())
        n = 2 * (steps - 1)
        cpu_ms = 1e3 * (time.process_time() - c0 + _cpu_s(pids) - w0) / n
        row(f"async, 2 workers: {steps - 1} steps each", n / (time.perf_counter() - t), before, cpu_ms=cpu_ms, cores=2)
    finally:
        venv.close()
    env = gym.make(ENV_ID, **kw)
    env.reset(seed=0)  # Taichi start and kernel compilation
    before = load()
    t = time.perf_counter()
    env.reset(seed=1)
    row("1 environment: reset (spawn + settle)", time.perf_counter() - t, before, "s")
    env.action_space.seed(0)
    before = load()
    t, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(env.action_space.sample())
    cpu_ms = 1e3 * (time.process_time() - c0) / steps
    row(f"1 environment: {steps} steps", steps / (time.perf_counter() - t), before, cpu_ms=cpu_ms)
    env.close()


def parity(sweeps: int, seed: int) -> None:
    out = Path(tempfile.mkdtemp(prefix="bench_env_parity_"))
    cmd = [sys.executable, "-m", "sandsim", "+task=gather", "planner=ours", f"seed={seed}", f"sweeps={sweeps}",
           "backend=sim", "rerun.enabled=false", "progress=false", f"hydra.run.dir={out}"]
    print("$", " ".join(cmd[1:]), f"(load {load()})", flush=True)
    t = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    cli_s = time.perf_counter() - t
    cli = [float(r["emd_mm"]) for r in csv.DictReader(open(out / "metrics.csv", encoding="utf-8"))]
    t = time.perf_counter()
    env = gym.make(ENV_ID, task="gather", planner="ours", backend="sim", sweeps=sweeps)
    obs, info = env.reset(seed=seed)
    policy = PlannerPolicy("ours", seed=seed, env=env)
    emds = [info["emd_mm"]]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        emds.append(info["emd_mm"])
        done = terminated or truncated
    env.close()
    env_s = time.perf_counter() - t
    print(f"CLI ({cli_s:.0f} s):         " + " ".join(f"{e:.4f}" for e in cli))
    print(f"environment ({env_s:.0f} s): " + " ".join(f"{e:.4f}" for e in emds))
    print(f"final EMD difference: {abs(emds[-1] - cli[-1]):.6f} mm (load {load()})")


def replay(seeds: int) -> None:
    """How often the environment driven by PlannerPolicy gives the CLI episode's EMD sequence exactly,
    on the push model: with ``env=`` (exact maps and sweeps, as documented), with ``env=`` but plain
    float64 actions (the sweep through the action's round trip), and without ``env`` (float32 maps)."""
    from planners.base import PlannerError
    from sandsim.envs import compose_config
    from sandsim.experiment.episode import EpisodeCallback, build, run_episode

    class Recorder(EpisodeCallback):
        def __init__(self):
            self.emd = []

        def on_start(self, episode, initial, target):
            self.emd.append(envs_mod.measure(initial, target, episode.iou_threshold_m)[0])

        def on_step(self, episode, step, sweep, current, row, info):
            self.emd.append(row["emd_mm"])

    variants = {"env= (exact maps, PlannedAction)": lambda a: a, "env=, plain float64 actions": np.asarray,
                "no env (float32 maps)": None}
    same = dict.fromkeys(variants, 0)
    n = 0
    for task, init in (("letter", "blob1"), ("gather", "uniform"), ("sep2", "blob1"), ("sep4", "blob4")):
        for planner in ("ours", "ours_paper", "max_ot", "diff_map"):
            for seed in range(seeds):
                overrides = [f"+task={task}", f"init={init}", f"planner={planner}", f"seed={seed}", "backend=push_model"]
                ep = build(compose_config(["progress=false", *overrides]))
                rec = Recorder()
                ep.callbacks.append(rec)
                run_episode(ep, tempfile.mkdtemp(prefix="bench_env_replay_"))
                n += 1
                for name, wrap in variants.items():
                    env = gym.make(ENV_ID, overrides=overrides, success_emd_mm=0.0)
                    obs, info = env.reset(seed=seed)
                    policy = PlannerPolicy(planner, seed=seed, env=env if wrap is not None else None)
                    emds, done = [info["emd_mm"]], False
                    while not done:
                        try:
                            action = policy(obs)
                        except PlannerError:
                            break
                        obs, _, terminated, truncated, info = env.step(wrap(action) if wrap else action)
                        emds.append(info["emd_mm"])
                        done = terminated or truncated
                    same[name] += emds == rec.emd
    print(f"\nPush model, {n} episodes (letter/blob1, gather/uniform, sep2/blob1, sep4/blob4 x ours, ours_paper, "
          f"max_ot, diff_map x seeds 0-{seeds - 1}): EMD sequence identical to the CLI's, every step")
    print("\n| PlannerPolicy | identical episodes |\n|---|---|")
    for name, k in same.items():
        print(f"| {name} | {k} / {n} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--push-steps", type=int, default=4000)
    p.add_argument("--sim-steps", type=int, default=4)
    p.add_argument("--sim-volume", type=float, default=3e-4)
    p.add_argument("--no-sim", action="store_true")
    p.add_argument("--parity", action="store_true")
    p.add_argument("--parity-sweeps", type=int, default=3)
    p.add_argument("--parity-seed", type=int, default=0)
    p.add_argument("--replay", action="store_true")
    p.add_argument("--replay-seeds", type=int, default=3)
    args = p.parse_args()
    print(f"Machine: {machine()}; load average {load()}; {time.strftime('%Y-%m-%d %H:%M')}")
    if args.parity:
        parity(args.parity_sweeps, args.parity_seed)
        return
    if args.replay:
        replay(args.replay_seeds)
        return
    push_model(args.push_steps)
    if not args.no_sim:
        simulator(args.sim_steps, args.sim_volume)


if __name__ == "__main__":
    main()
