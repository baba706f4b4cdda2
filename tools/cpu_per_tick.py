"""CPU per tick of `swarm run`: the world process and all robot processes (getrusage).

    python tools/cpu_per_tick.py                                  # the paper case, 40 s
    python tools/cpu_per_tick.py configs/hexagon_regulation.toml --set run.duration_s=20

Prints ticks/s while ticking and the CPU seconds per tick of the world (this process)
and of the robots (its children, all of them, start-up included). Wall time is noisy on
a shared machine; CPU per tick much less so. To compare two commits in one sitting,
check the other out in a worktree and alternate runs:

    git worktree add /tmp/other COMMIT
    (cd /tmp && PYTHONPATH=/tmp/other python /path/to/tools/cpu_per_tick.py)
    (cd /tmp && PYTHONPATH=/path/to/repo python /path/to/tools/cpu_per_tick.py)

(from a directory outside both trees, so that the robot processes import the same
commit as the world).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from swarm.config import load_config
from swarm.launcher import serve

ROOT = Path(__file__).resolve().parents[1]


def cpu(who: int) -> tuple[float, float]:
    r = resource.getrusage(who)
    return r.ru_utime, r.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default=str(ROOT / "configs" /
                                                         "hexagon_tracking.toml"))
    parser.add_argument("--set", action="append", default=None,
                        help="dotted.key=value (default: run.duration_s=40)")
    args = parser.parse_args()
    cfg = load_config(Path(args.config), args.set or ["run.duration_s=40"])
    start = time.monotonic()
    world0, robots0 = cpu(resource.RUSAGE_SELF), cpu(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        outcome = serve(cfg, Path(tmp) / "run.mcap", spawn=True)
    wall = time.monotonic() - start
    world1, robots1 = cpu(resource.RUSAGE_SELF), cpu(resource.RUSAGE_CHILDREN)
    if outcome.exit_code != 0:
        raise SystemExit(f"swarm run failed: {outcome.error}")
    ticks = cfg.run.ticks
    per_tick = [1e6 * (sum(b) - sum(a)) / ticks for a, b in ((world0, world1),
                                                             (robots0, robots1))]
    sys_us = 1e6 * (robots1[1] - robots0[1]) / ticks
    print(f"{cfg.name}: {ticks / (wall - outcome.launch_s):.0f} ticks/s; CPU per tick: "
          f"world {per_tick[0]:.0f} us, robots {per_tick[1]:.0f} us (of it system "
          f"{sys_us:.0f} us)")


if __name__ == "__main__":
    main()
