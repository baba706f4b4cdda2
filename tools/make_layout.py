"""Write the Foxglove layout shipped in docs/swarm_layout.json.

    python tools/make_layout.py --robots 0 1 2 3 4 5 --out docs/swarm_layout.json

Panels: a 3D view of /scene in the world frame, the formation RMS, every robot's
position error, the controller telemetry (rho, alpha, z) of each robot, commands, the
age of each robot's view of its first in-edge (impaired links; empty otherwise) and the
/log events. Built with foxglove-sdk's layout types so the JSON follows Foxglove's
own format.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from foxglove import layouts as L


def series(path: str, label: str) -> L.PlotSeries:
    return L.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")


def build(robots: list[int]) -> L.Layout:
    three_d = L.ThreeDeePanel(title="Swarm", config=L.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none",
        topics={"/scene": L.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    rms = L.PlotPanel(title="Formation RMS error (m)", config=L.PlotConfig(
        paths=[series("/formation/error.rms", "RMS")], show_legend=True))
    errors = L.PlotPanel(title="Position error per robot (m)", config=L.PlotConfig(
        paths=[series(f"/formation/error.errors[{k}]", f"robot {r}")
               for k, r in enumerate(robots)], show_legend=True))
    telemetry = L.PlotPanel(title="Controller: rho, alpha, z", config=L.PlotConfig(
        paths=[series(f"/robots/{r}/telemetry.{f}", f"{f} {r}")
               for r in robots for f in ("rho", "alpha", "z")], show_legend=False))
    commands = L.PlotPanel(title="Commands v (m/s), omega (rad/s)", config=L.PlotConfig(
        paths=[series(f"/robots/{r}/command.{f}", f"{f} {r}")
               for r in robots for f in ("v", "omega")], show_legend=False))
    links = L.PlotPanel(title="Links: age of the view in use (s), first in-edge",
                        config=L.PlotConfig(paths=[series(f"/robots/{r}/links.age_s[0]",
                                                          f"robot {r}") for r in robots],
                                            show_legend=True))
    log = L.LogPanel(title="Events")
    right = L.SplitContainer(direction="column", items=[
        L.SplitItem(content=rms), L.SplitItem(content=errors),
        L.SplitItem(content=telemetry), L.SplitItem(content=commands),
        L.SplitItem(content=links)])
    left = L.SplitContainer(direction="column", items=[
        L.SplitItem(proportion=3, content=three_d), L.SplitItem(proportion=1, content=log)])
    return L.Layout(content=L.SplitContainer(direction="row", items=[
        L.SplitItem(proportion=3, content=left), L.SplitItem(proportion=2, content=right)]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=list(range(6)))
    parser.add_argument("--out", type=Path, default=Path("docs/swarm_layout.json"))
    args = parser.parse_args()
    args.out.write_text(build(args.robots).to_json() + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
