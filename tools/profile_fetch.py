#!/usr/bin/env python3
"""Where a fetch's wall time goes: the CPU seconds of every service process over whole fetches.

Runs fetches through the services as ``tools/bench_fetch.py`` does (one mesh, each service its
own process, the world's realistic defaults), and reads each process's CPU time (user + system,
``/proc/PID/stat``, so Linux only) when its fetch has ended; the per-fetch services (world,
odometry, localization, planner) are restarted for every scene, the others (router, catalog,
tag_sensing, proximity, grasp) stay and are counted from the mesh's start. Prints, per service, its
CPU seconds summed over the fetches and its share, beside the fetches' wall time.

``--cprofile NAME`` also runs that service under cProfile (a ``sitecustomize`` on its
``PYTHONPATH`` starts the profiler and writes it when the service stops) and prints its functions
by their own time.

    python tools/profile_fetch.py                         # small_lab LOS, seeds 2001-2003
    python tools/profile_fetch.py --rooms cluttered_office --settings nlos --seeds 2
    python tools/profile_fetch.py --seeds 1 --cprofile tag_sensing
"""

from __future__ import annotations

import argparse
import os
import pathlib
import pstats
import sys
import tempfile
import time

from rfcompass.experiments.fetching import describe, run_scene
from rfcompass.experiments.meshrun import STABLE, ExperimentMesh
from rfcompass.experiments.tables import cpu_model

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a running process (and of its waited-for children), or None."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return sum(int(v) for v in fields[11:15]) / TICK  # utime, stime, cutime, cstime


HOOK = """import atexit, cProfile, os
_out = os.environ.get("RFC_CPROFILE")
if _out:
    _p = cProfile.Profile()
    _p.enable()
    atexit.register(lambda: (_p.disable(), _p.dump_stats(_out)))
"""


def run_all(em: ExperimentMesh, args) -> tuple[dict[str, float], float]:
    """Every scene's fetch: each per-fetch service's CPU when its fetch ended, the others' at the end;
    and the fetches' wall time."""
    cpu: dict[str, float] = {}
    wall = 0.0
    for room in args.rooms:
        for setting in args.settings:
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                t0 = time.monotonic()
                r = run_scene(em, room, setting, seed, timeout=args.timeout)
                wall += time.monotonic() - t0
                print(f"  {describe(r)}", flush=True)
                for name, proc in em.mesh.procs.items():  # the per-fetch services restart with the next scene
                    if name not in ("router", *STABLE) and proc.popen is not None:
                        c = cpu_seconds(proc.popen.pid)
                        if c is not None:
                            cpu[name] = cpu.get(name, 0.0) + c
    for name in ("router", *STABLE):
        proc = em.mesh.procs.get(name)
        c = None if proc is None or proc.popen is None else cpu_seconds(proc.popen.pid)
        if c is not None:
            cpu[name] = c
    return cpu, wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rooms", nargs="+", default=["small_lab"])
    ap.add_argument("--settings", nargs="+", choices=("los", "nlos"), default=["los"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=2001)
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--cprofile", metavar="SERVICE", help="run this service under cProfile and print its profile")
    ap.add_argument("--top", type=int, default=15, help="functions of the profile printed")
    args = ap.parse_args(argv)
    if not pathlib.Path("/proc/self/stat").exists():
        print("this tool reads /proc (Linux)", file=sys.stderr)
        return 2
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} before")
    with tempfile.TemporaryDirectory(prefix="profile-fetch-") as tmp:
        em = ExperimentMesh(pathlib.Path(tmp), log=lambda line: None)
        prof = pathlib.Path(tmp) / f"{args.cprofile}.prof"
        if args.cprofile:
            hook = pathlib.Path(tmp) / "hook"
            hook.mkdir()
            (hook / "sitecustomize.py").write_text(HOOK)
            em.mesh.prefix_cmd = {args.cprofile: ["env", f"PYTHONPATH={hook}", f"RFC_CPROFILE={prof}"]}
        with em:
            cpu, wall = run_all(em, args)
        total = sum(cpu.values())
        print(f"\nwall time of the fetches (restarts included): {wall:.1f} s; CPU of all services: {total:.1f} s "
              f"({total / max(wall, 1e-9):.2f} cores busy on average); load average {os.getloadavg()[0]:.2f} after\n")
        print("| service | CPU s | share |")
        print("|---|---|---|")
        for name, c in sorted(cpu.items(), key=lambda kv: -kv[1]):
            print(f"| {name} | {c:.1f} | {100 * c / max(total, 1e-9):.0f} % |")
        if args.cprofile and prof.exists():
            print(f"\ncProfile of {args.cprofile} over the fetches, by own time:\n")
            pstats.Stats(str(prof)).sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
