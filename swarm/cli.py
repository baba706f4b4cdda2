"""The ``swarm`` command line."""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import re
import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import typer

from swarm import __version__
from swarm.errors import ConfigError, LogError, OutputError, SwarmError, shorten
from swarm.interrupts import StopFlag

app = typer.Typer(
    help="Emulate a swarm of unicycle robots under a distributed formation controller.\n\n"
    "Configs are TOML topology files (see configs/); logs are MCAP files that open in "
    "Foxglove.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

ConfigArg = Annotated[Path, typer.Argument(help="Topology config (TOML).", show_default=False)]
LogArg = Annotated[Path, typer.Argument(help="Run log (MCAP) written by simulate or run.",
                                        show_default=False)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", metavar="KEY=VALUE",
    help="Override a config key, validated like the file: dotted.key=value (repeatable), "
    "e.g. --set controller.law=tracking --set robots.2.pose=[0,0,0].")]
SeedOpt = Annotated[int | None, typer.Option(help="Random seed (overrides run.seed).")]
OutOpt = Annotated[Path, typer.Option(
    "--out", "-o", help="MCAP log to write: written as <stem>.partial.mcap, renamed to this "
    "when the run completes (an interrupted or failed run keeps the partial name).")]
ForceOpt = Annotated[bool, typer.Option(
    "--force", help="Replace an existing output file (and a stale partial file an earlier "
    "run left).")]
ProgressOpt = Annotated[bool, typer.Option(help="Show a progress bar on runs over 1 s.")]
ModeOpt = Annotated[str | None, typer.Option(
    "--mode", help="lockstep: the world is the clock, deterministic, equal to simulate "
    "(default; emulator.mode); realtime: ticks paced to the wall clock, robots act on "
    "arrival, link delays are wall-clock delays.", show_default=False)]
SpeedOpt = Annotated[float | None, typer.Option(
    "--speed", help="Realtime only: simulated seconds per wall second (emulator.speed, "
    "default 1).", show_default=False)]
DelayOpt = Annotated[float | None, typer.Option(
    "--delay-ms", help="Delay of every link, ms (= --set links.delay_ms=...; applied after "
    "--set).", show_default=False)]
JitterOpt = Annotated[float | None, typer.Option(
    "--jitter-ms", help="Jitter of every link, ms (links.jitter_ms).", show_default=False)]
LossOpt = Annotated[float | None, typer.Option(
    "--loss", help="Independent loss probability of every link, 0..1 (links.loss).",
    show_default=False)]
LiveOpt = Annotated[bool, typer.Option(
    "--live", help="Also serve the run live to Foxglove while it is recorded: a WebSocket "
    "server (Foxglove: Open connection > Foxglove WebSocket, ws://localhost:8765) with the "
    "log's channels and the simulated time; the log is the same.")]
LivePortOpt = Annotated[int | None, typer.Option(
    "--live-port", help="Port of --live (default 8765; 0: any free port, printed).",
    min=0, max=65535, show_default=False)]
LiveHostOpt = Annotated[str | None, typer.Option(
    "--live-host", help="Address --live listens on (default 127.0.0.1: this machine only; "
    "another one shows the run to whoever can reach it).", show_default=False)]


TRACEBACK_ENV = "SWARM_TRACEBACK"  # set to 1 to see the traceback of an internal error
_RUST_PATH = re.compile(r"\s+at\s+\S+\.rs(:\d+)*")  # "at /home/.../src/lib.rs:12:5"


def _clean(text: str) -> str:
    """A message as the user sees it: no Rust source paths from a library's error."""
    return _RUST_PATH.sub("", text)


def command(*args, **kwargs):
    """app.command() whose errors end in one clean message and the documented exit code.

    A SwarmError prints ``error: ...`` and exits with its ``exit_code`` (2: bad input;
    1: a fault at run time); Ctrl-C outside a run exits 130; anything else is a bug:
    one line ``internal error: ...`` and exit 1 (the traceback with SWARM_TRACEBACK=1).
    A reader that closes the output early (``| head``) ends it quietly, exit 141 as a
    SIGPIPE would.
    """

    def wrap(fn):
        @functools.wraps(fn)
        def run(*a, **kw):
            try:
                return fn(*a, **kw)
            except SwarmError as exc:
                typer.echo(f"error: {_clean(str(exc))}", err=True)
                raise typer.Exit(exc.exit_code) from None
            except (typer.Exit, typer.Abort, typer.TyperException):
                raise  # typer's own: an exit code, or a usage error it prints itself
            except KeyboardInterrupt:
                typer.echo("interrupted", err=True)
                raise typer.Exit(130) from None
            except BrokenPipeError:  # `swarm inspect LOG | head`: the reader has enough
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
                raise typer.Exit(128 + signal.SIGPIPE) from None
            except Exception as exc:  # noqa: BLE001 - the last resort: a bug, said so
                if os.environ.get(TRACEBACK_ENV):
                    raise
                what = _clean(str(exc)) or "no message"
                typer.echo(f"internal error: {type(exc).__name__}: {what} (a bug in swarm; "
                           f"run again with {TRACEBACK_ENV}=1 for the traceback)", err=True)
                raise typer.Exit(1) from None

        return app.command(*args, **kwargs)(run)

    return wrap


def _bounded(low: float, high: float, *, open_low: bool = False):
    """A typer callback: the option's value (if given) must be finite, in its range."""

    def check(value: float | None) -> float | None:
        if value is None:
            return None
        below = value <= low if open_low else value < low
        if not math.isfinite(value) or below or value > high:
            side = "(" if open_low else "["
            raise typer.BadParameter(f"found {value!r}, expected a number in "
                                     f"{side}{low:g}, {high:g}]")
        return value

    return check


def _load(config: Path, sets: list[str] | None, seed: int | None = None,
          delay_ms: float | None = None, jitter_ms: float | None = None,
          loss: float | None = None):
    from swarm.config import link_sets, load_config

    sets = list(sets or []) + link_sets(delay_ms, jitter_ms, loss)
    if seed is not None:
        sets.append(f"run.seed={seed}")
    cfg = load_config(config, sets)
    for w in cfg.warnings:
        typer.echo(f"warning: {w}", err=True)
    return cfg


def live_options(live: bool, port: int | None, host: str | None):
    """The swarm.live.LiveOptions of --live, --live-port, --live-host (None: no live view)."""
    from swarm.live import LiveOptions

    if not live:
        if port is not None or host is not None:
            raise SwarmError("--live-port and --live-host set up --live: add --live")
        return None
    given = {"port": port, "host": host}
    return LiveOptions(**{k: v for k, v in given.items() if v is not None},
                       say=lambda text: typer.echo(text, err=True))


def mode_sets(mode: str | None, speed: float | None) -> list[str]:
    """--set items for --mode and --speed, when given."""
    return ([f"emulator.mode={mode}"] if mode is not None else []) + \
        ([f"emulator.speed={speed!r}"] if speed is not None else [])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"swarm {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Emulate a swarm of unicycle robots under a distributed formation controller."""


@command()
def validate(config: ConfigArg, set_: SetOpt = None) -> None:
    """Check a config and print what it describes; exit 2 on any error."""
    cfg = _load(config, set_)
    depths = cfg.depths()
    from swarm.reference import mean_abs_rate

    rate = mean_abs_rate(cfg.reference.omega_d)
    case = cfg.assumption_case()
    case_text = {
        "A1": f"A1 (omega_d persistently exciting, mu1/T = {rate:.4g}): tracking"
        if rate else "A1",
        "A2": "A2 (v_d, omega_d in L1): regulation",
        "neither": "neither case of Assumption 1",
    }[case]
    typer.echo(f"{cfg.name}: ok")
    typer.echo(f"  robots      {len(cfg.robots)} (leader {cfg.leader_id})")
    derived = "formation" in cfg.raw or any(
        isinstance(r, dict) and "target" in r for r in cfg.raw.get("robots", []))
    typer.echo(f"  edges       {len(cfg.edges)}; spanning tree depth {max(depths)}"
               + ("; offsets derived from the formation:" if derived else ""))
    if derived:
        for e in cfg.edges[:50]:
            typer.echo(f"              {e.source} -> {e.target}  offset "
                       f"({e.offset[0]:.6g}, {e.offset[1]:.6g})  weight {e.weight:g}")
        if len(cfg.edges) > 50:
            typer.echo(f"              ... and {len(cfg.edges) - 50} more")
    typer.echo(f"  reference   {case_text}")
    typer.echo(f"  controller  {cfg.controller.law}, z_source {cfg.controller.z_source}, "
               f"k1 {cfg.controller.k1:g}, k2 {cfg.controller.k2:g}, "
               f"lambda2 {cfg.controller.lambda2:g}")
    typer.echo(f"  run         {cfg.run.ticks} ticks of {cfg.run.dt_s:g} s "
               f"({cfg.run.duration_s:g} s simulated), seed {cfg.run.seed}")
    typer.echo(f"  links       {_describe_links(cfg.links)}")
    typer.echo(f"  emulator    {cfg.emulator.mode}"
               + (f" at speed {cfg.emulator.speed:g}" if cfg.emulator.mode == "realtime" else "")
               + f", on_timeout {cfg.emulator.on_timeout}")


@command()
def new(
    out: Annotated[Path, typer.Option("--out", "-o", help="Config (TOML) to write.",
                                      show_default=False)],
    robots: Annotated[int, typer.Option(min=2, max=1000, help="Number of robots, the "
                                        "leader included.")] = 6,
    shape: Annotated[str, typer.Option(help="polygon, circle, line, wedge or grid.")] =
    "polygon",
    topology: Annotated[str, typer.Option(help="Who listens to whom: chain, star (every "
                                          "robot to the leader) or tree (each to its "
                                          "nearest predecessor).")] = "chain",
    seed: Annotated[int, typer.Option(min=0, max=2**63 - 1, help="Seed of the random "
                                      "start poses (and of the link model).")] = 0,
    reference: Annotated[str, typer.Option(help="tracking (v_d = 1, omega_d = cos t) or "
                                           "regulation (at rest).")] = "tracking",
    size: Annotated[float | None, typer.Option(
        help="The shape's size in m: polygon side, circle radius, or spacing (default: "
        "neighbours 2 m apart).", show_default=False)] = None,
    force: ForceOpt = False,
) -> None:
    """Write a commented, valid config for a formation: `swarm new --robots 12 --shape
    circle --topology tree --seed 3 --out my.toml`."""
    import math

    from swarm.config import config_from_dict, parse_toml
    from swarm.formation import SHAPES, TOPOLOGIES
    from swarm.newconfig import REFERENCES, new_config
    from swarm.outputs import check_output, write_file

    for option, value, options in (("--shape", shape, SHAPES), ("--topology", topology,
                                                                 TOPOLOGIES),
                                   ("--reference", reference, tuple(REFERENCES))):
        if value not in options:
            raise SwarmError(f"{option}: found {value!r}, expected one of "
                             f"{', '.join(options)}")
    if size is not None and not (math.isfinite(size) and 0 < size <= 1e4):
        raise SwarmError(f"--size: found {size!r}, expected a number in (0, 1e4] m")
    check_output(out, force=force)
    text = new_config(robots, shape, topology, seed, reference, size)
    try:  # what it writes validates; if not, the options asked for too much
        config_from_dict(parse_toml(text), out.name)
    except ConfigError as exc:
        problems = str(exc).splitlines()
        more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise SwarmError(f"--robots {robots} --shape {shape} --size {size:g}: the config "
                         f"would not be valid ({problems[0].split(': ', 1)[-1]}{more}); "
                         "nothing written, use a smaller --size") from None
    written = write_file(out, lambda p: p.write_text(text), force=force)
    typer.echo(f"wrote {written} ({robots} robots, {shape}, {topology}, {reference}); "
               f"next: swarm validate {written}")


@command()
def schema(
    markdown: Annotated[bool, typer.Option(
        "--markdown", help="Print the README's table of config keys instead.")] = False,
) -> None:
    """Print the JSON Schema of a config (the one shipped as swarm-config.schema.json,
    which the shipped configs name in their '#:schema' line for TOML editors)."""
    from swarm.schema import markdown_table, schema_text

    typer.echo(markdown_table() if markdown else schema_text(), nl=False)


def _describe_links(links) -> str:
    """One line: the non-default parameters of the default, command and override links."""
    from swarm.links import LinkProfile

    def brief(p: LinkProfile) -> str:
        base = LinkProfile()
        parts = [f"{k} {getattr(p, k):g}" if isinstance(getattr(p, k), float)
                 else f"{k} {getattr(p, k)}"
                 for k in p.__dataclass_fields__ if getattr(p, k) != getattr(base, k)]
        return ", ".join(parts) or "unimpaired"

    if links.identity:
        return "unimpaired (every message delivered at once)"
    text = f"every edge: {brief(links.default)}; command: {brief(links.command)}"
    if links.overrides:
        text += f"; {len(links.overrides)} override(s)"
    return text + f"; stale after {links.stale_after_s:g} s"


class _Progress:
    """A progress bar on stderr that appears only once a run has taken over a second."""

    def __init__(self, total: int, dt: float, enabled: bool, label: str = "simulating"):
        self.total, self.dt, self.enabled, self.label = total, dt, enabled, label
        self.start = time.perf_counter()
        self.bar = None
        self.task = None

    def __call__(self, k: int, total: int) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if self.bar is None:
            if elapsed < 1.0:
                return
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                TextColumn("{task.fields[sim]}"), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)
            self.task = self.bar.add_task(self.label, total=total, sim="")
            self.bar.start()
        rate = k / elapsed if elapsed > 0 else 0.0
        self.bar.update(self.task, completed=k,
                        sim=f"t = {k * self.dt:.1f} s, {rate:,.0f} ticks/s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def print_summary(summary: dict, out: Path, wall_s: float) -> None:
    """The end-of-run summary shared by simulate and run."""
    fmt = lambda v, unit="": "-" if v is None else f"{v:.4g}{unit}"  # noqa: E731
    ticks = summary["ticks"]
    rate = ticks / wall_s if wall_s > 0 else float("inf")
    state = "aborted" if summary.get("error") else \
        "interrupted" if summary["interrupted"] else "done"
    typer.echo(f"{state}: {ticks} ticks, "
               f"{summary['simulated_s']:g} s simulated in {wall_s:.2f} s wall "
               f"({rate:,.0f} ticks/s, {summary['simulated_s'] / max(wall_s, 1e-9):.1f}x "
               "real time)")
    typer.echo(f"  final RMS {fmt(summary['final_rms'], ' m')}, peak RMS "
               f"{fmt(summary['peak_rms'], ' m')}, settling time (RMS < "
               f"{summary['settle_threshold']:g} m) {fmt(summary['settling_time_s'], ' s')}")
    for key, value in summary.get("counters", {}).items():
        typer.echo(f"  {key}: {value}")
    typer.echo(f"  log: {out}")
    late = summary.get("counters", {}).get("late_ticks", 0)
    if late > 0.1 * ticks:
        typer.echo(f"warning: realtime: {late} of {ticks} ticks started late; this machine "
                   "cannot keep up with that --speed (try a lower one)", err=True)


@command()
def simulate(
    config: ConfigArg,
    out: OutOpt = Path("run.mcap"),
    set_: SetOpt = None,
    seed: SeedOpt = None,
    delay_ms: DelayOpt = None,
    jitter_ms: JitterOpt = None,
    loss: LossOpt = None,
    progress: ProgressOpt = True,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    speed: Annotated[float | None, typer.Option(
        "--speed", help="With --live: simulated seconds per wall second (default 1, "
        "0.001-1000 as emulator.speed); without --live a run goes as fast as it can.",
        show_default=False)] = None,
    force: ForceOpt = False,
) -> None:
    """Run a config in one process (the in-process engine) and write its MCAP log."""
    from swarm.engine import simulate as run_engine
    from swarm.live import wall_clock_pacer
    from swarm.outputs import check_output
    from swarm.recorder import Recorder

    cfg = _load(config, set_, seed, delay_ms, jitter_ms, loss)
    view = live_options(live, live_port, live_host)
    if speed is not None and (view is None or not 1e-3 <= speed <= 1000.0):
        raise SwarmError(f"--speed paces a live view: add --live, and give a speed > 0 "
                         f"(found {speed!r}, expected 0.001 to 1000, as emulator.speed)")
    pace = wall_clock_pacer(cfg.run.dt_s, speed or 1.0) if view else None
    check_output(out, force=force, inputs=[(config, "the config file")])
    bar = _Progress(cfg.run.ticks, cfg.run.dt_s, progress and sys.stderr.isatty())
    start = time.perf_counter()
    with Recorder(out, cfg, engine="inprocess", force=force, live=view) as rec:
        try:
            with StopFlag() as stop:
                result = run_engine(cfg, rec, progress=bar, stop=lambda: bool(stop),
                                    on_tick=pace)
        finally:
            bar.close()
        summary = result.summary()
        log = rec.close(summary)
    print_summary(summary, log, time.perf_counter() - start)
    if result.error:
        typer.echo(f"error: {result.error}", err=True)
        typer.echo(f"  log (finalised, incomplete): {log}", err=True)
        raise typer.Exit(1)
    if result.interrupted:
        typer.echo(f"interrupted; the log is finalised and readable: {log}", err=True)
        raise typer.Exit(143 if stop.signum == signal.SIGTERM else 130)


@command()
def inspect(
    log: LogArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (strict "
                                          "JSON: NaN is null), with the same data.")] = False,
    threshold: Annotated[float | None, typer.Option(
        help="RMS (m) for the settling time; default: the run's record.settle_threshold.",
        callback=_bounded(0.0, 1e6, open_low=True))] = None,
) -> None:
    """Summarise a log: duration, final/peak RMS, settling time, the run's counters (links,
    transport, faults, held robots), its events (counts by level; the first faults, lost
    and returned neighbours and warnings, with their simulated time) and its topics."""
    from swarm.logfile import formation_report, json_safe
    from swarm.mcapscan import recover_hint

    report = formation_report(log, threshold)
    if as_json:
        typer.echo(json.dumps(json_safe(report), indent=2, allow_nan=False))
        return
    fmt = lambda v, unit="": "-" if v is None else f"{v:.4g}{unit}"  # noqa: E731
    if not report["finished_file"]:
        typer.echo(f"warning: {log} is unfinished: its writer did not close it (a killed "
                   f"run?){recover_hint(log)}", err=True)
    for problem in report["problems"]:
        typer.echo(f"warning: {problem}", err=True)
    typer.echo(f"{log}: {report['messages']} messages over {report['duration_s']:.3f} s "
               f"(simulated), {len(report['robots'])} robots, engine {report['engine']}, "
               f"seed {report['seed']}{'' if report['complete'] else ', INCOMPLETE run'}")
    typer.echo(f"  final RMS {fmt(report['final_rms'], ' m')}, peak RMS "
               f"{fmt(report['peak_rms'], ' m')}, settling time (RMS < "
               f"{report['settle_threshold']:g} m) {fmt(report['settling_time_s'], ' s')}")
    if report["counters"]:
        when = "at the end"
        if report["counters_t_s"] is not None:
            typer.echo(f"  counters as of t = {report['counters_t_s']:g} s (the last /stats; "
                       "the log has no summary)")
            when = "then"
        for line in counter_lines(report["counters"], when):
            typer.echo(f"  {line}")
    if report["events"] is not None:
        for line in event_lines(report["events"]):
            typer.echo(f"  {line}")
    typer.echo("  topics (messages):")
    width = max((len(t) for t in report["topics"]), default=0)
    for topic, count in report["topics"].items():
        typer.echo(f"    {topic:<{width}}  {count}")


def _count(value) -> bool:
    """A count as the world writes it (a foreign or forged log may hold anything)."""
    return type(value) is int and 0 <= value < 2**63


# the counters of the emulator's world (swarm.world.World.summary_counters), by line
_TRANSPORT = {
    "commands": {"commands_received": "{} received", "commands_dropped": "{} dropped",
                 "commands_forged": "{} of them forged", "commands_late": "{} late",
                 "commands_duplicate": "{} duplicates"},
    "transport": {"sensors_resent": "{} readings resent",
                  "robot_dropped": "{} messages dropped by the robots",
                  "refused": "{} processes refused", "late_ticks": "{} ticks started late"},
}


def counter_lines(counters: dict, when: str = "at the end") -> list[str]:
    """The run's counters (a summary's ``counters``, or a /stats message's, taken
    ``when``) as text: the link totals, the transport's counts, faults and held robots;
    a counter of another name or form as it is, so that none is left out."""
    c = dict(counters)
    lines = []
    for name in ("links", "command_links"):
        t = c.pop(name, None)
        fields = ("sent", "lost", "duplicates", "in_flight")
        if isinstance(t, dict) and all(_count(t.get(k)) for k in fields):
            lines.append(f"{name.replace('_', ' ')}: " + (
                f"{t['lost']} of {t['sent']} lost ({100 * t['lost'] / t['sent']:.1f} %), "
                f"{t['duplicates']} duplicates, {t['in_flight']} in flight {when}"
                if t["sent"] else "none sent"))
        elif t is not None:
            c[name] = t  # not the shape of link totals: shown as it is
    for heading, phrases in _TRANSPORT.items():
        said = [text.format(c.pop(name)) for name, text in phrases.items()
                if _count(c.get(name))]
        if said:
            lines.append(f"{heading}: " + ", ".join(said))
    held = c.get("held_robots")
    if _count(c.get("faults")) and (held is None or isinstance(held, list)
                                     and all(_count(i) for i in held)):
        c.pop("held_robots", None)
        lines.append(f"faults: {c.pop('faults')}; held at rest: "
                     + (", ".join(f"robot {i}" for i in held) if held else "none"))
    if c:
        lines.append("other counters: " + ", ".join(f"{k} {_brief(v)}" for k, v in c.items()))
    return lines


def event_lines(events: dict) -> list[str]:
    """A swarm.events.summarize as text: the counts by level, then per group the first
    few events with their simulated time and how many more there are."""
    from swarm.events import GROUPS, OTHER

    levels = ", ".join(f"{level} {n}" for level, n in events["levels"].items())
    lines = [f"events: {events['count']}" + (f" ({levels})" if levels else "")]
    for group in [*GROUPS.values(), OTHER]:
        found = events[group]
        if found["count"]:
            lines.append(f"  {group.replace('_', ' ')}: {found['count']}")
            lines += [f"    t = {e['t_s']:g} s  {_brief(e['message'])}" for e in found["first"]]
            if found["count"] > len(found["first"]):
                lines.append(f"    and {found['count'] - len(found['first'])} more")
    return lines


def _brief(value, limit: int = 160) -> str:
    """A value of a log, on one line and at most ``limit`` characters: it may come from
    any file, so control characters are shown as spaces."""
    text = value if isinstance(value, str) else json.dumps(value, default=str)
    return shorten("".join(ch if ch.isprintable() else " " for ch in text), limit)


@command()
def export(
    log: LogArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory for the CSV files "
                                      "(made if missing).")],
    force: ForceOpt = False,
) -> None:
    """Write CSVs of a log: poses.csv (t,robot,x,y,theta,v,omega), errors.csv
    (t,robot,error: each robot's distance from its place in the formation, m) and
    formation.csv (t,rms).

    Rows are sorted by t, then robot: "long" tables, one row per robot and tick, which
    pandas reads as they are; poses.csv and errors.csv share the keys t and robot
    (poses.merge(errors, on=["t", "robot"])), and errors.pivot(index="t",
    columns="robot", values="error") gives one column per robot. t is simulated time in
    s, printed as its tick is (59.55); every other number with all its digits (a float
    read back is the one in the log); nan: a value the log lacks (a tick whose command
    is missing). Existing CSVs are replaced only with --force."""
    from swarm.csvtext import time_text, value_text
    from swarm.logfile import read_formation, read_info, read_poses, robot_ids
    from swarm.outputs import check_output, write_file

    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file, expected a directory for the CSV files")
    files = {name: out / f"{name}.csv" for name in ("poses", "errors", "formation")}

    def check_files() -> None:
        for path in files.values():
            check_output(path, force=force, inputs=[(log, "the log")])

    if out.is_dir():
        check_files()  # before reading a long log
    ids = robot_ids(read_info(log))
    poses = read_poses(log, ids)
    t, rms, errors = read_formation(log)
    if errors.shape[1] != len(ids):
        raise LogError(f"{log}: /formation/error: found {errors.shape[1]} errors per "
                       f"message, expected one per robot ({len(ids)} robots: {ids}); is "
                       "this a swarm log?")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot make the directory: "
                          f"{exc.strerror or exc}") from None
    tables = {  # name -> (header, rows (t, robot ids, values) sorted by t, then robot)
        "poses": (["t", "robot", "x", "y", "theta", "v", "omega"],
                  sorted((r[0], rid, *r[1:]) for rid in ids for r in poses[rid])),
        "errors": (["t", "robot", "error"],
                   sorted((tk, rid, e) for tk, row in zip(t, errors, strict=True)
                          for rid, e in zip(ids, row, strict=True))),
        "formation": (["t", "rms"], list(zip(t, rms, strict=True))),
    }

    def writer(name: str):
        header, rows = tables[name]

        def write(path: Path) -> None:
            with path.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(header)
                w.writerows([time_text(tk), *(x if type(x) is int else value_text(x)
                                              for x in rest)] for tk, *rest in rows)
        return write

    check_files()
    written = [f"{write_file(files[name], writer(name), force=force)} "
               f"({len(tables[name][1])} rows)" for name in files]
    typer.echo("wrote " + ", ".join(written))


@command()
def plot(
    log: LogArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG to write (a name ending in "
                                      ".png).")],
    title: Annotated[str | None, typer.Option(
        help="Figure title, plain text (default: the config's name, engine, seed).")] = None,
    force: ForceOpt = False,
) -> None:
    """Plot paths in the plane and the RMS error against time (like the paper's Figs. 4-5)."""
    from swarm.outputs import check_output, write_file
    from swarm.plotting import plot_log

    check_output(out, force=force, inputs=[(log, "the log")], suffix=".png")
    typer.echo(f"wrote {write_file(out, lambda p: plot_log(log, p, title), force=force)}")


@command()
def recover(
    log: LogArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="MCAP file to write: the "
                                      "readable part of LOG, well-formed and indexed.")],
    force: ForceOpt = False,
) -> None:
    """Rewrite a partial, killed or damaged log into a well-formed MCAP file (what
    `mcap recover` does): every whole record up to where its writer stopped, the
    finished messages of an unfinished last chunk, and around damaged chunks. Exit 2
    when LOG is no MCAP file at all."""
    from swarm.logfile import open_log
    from swarm.mcapscan import Damage
    from swarm.mcapscan import recover as rewrite
    from swarm.outputs import check_output, write_file

    check_output(out, force=force, inputs=[(log, "the log to recover")])
    result = None

    def write(path: Path) -> None:
        nonlocal result
        with open_log(log) as src, path.open("wb") as dst:
            result = rewrite(src, dst)

    try:
        written = write_file(out, write, force=force)
    except Damage as exc:
        raise LogError(f"{log}: not a readable MCAP file: {exc.reason}") from None
    scan = result.scan
    state = "complete" if scan.complete else "unfinished" if scan.unfinished_at is not None \
        else "ended without a footer"
    typer.echo(f"wrote {written}: {result.messages} messages, {result.metadata} metadata "
               f"records from {log} ({state}; {scan.size} bytes)")
    if scan.unfinished_at is not None:
        typer.echo(f"  its last record, at byte {scan.unfinished_at}, was unfinished: "
                   f"{scan.salvaged} messages read from it")
    for problem in scan.damaged:
        typer.echo(f"  skipped {problem}", err=True)
    if result.orphans:
        typer.echo(f"  dropped {result.orphans} messages whose channel record was lost",
                   err=True)


def _serve(cfg, out: Path, progress: bool, **kwargs) -> None:
    from swarm.launcher import serve

    bar = _Progress(cfg.run.ticks, cfg.run.dt_s, progress and sys.stderr.isatty(), "running")
    start = time.perf_counter()
    try:
        outcome = serve(cfg, out, progress=bar, status=lambda s: typer.echo(s, err=True),
                        **kwargs)
    finally:
        bar.close()
    wall = time.perf_counter() - start
    if not kwargs.get("spawn"):  # waiting for robots started by hand is not run time
        wall -= outcome.launch_s
    log = outcome.log or out
    if outcome.result is not None and outcome.result.summary()["ticks"]:
        print_summary(outcome.result.summary(), log, wall)
        rss, pss = outcome.robot_peak_rss_mb, outcome.robot_pss_mb
        typer.echo(f"  launch to first tick {outcome.launch_s:.2f} s"
                   + (f"; per robot: PSS {max(pss.values()):.1f} MB" if pss else "")
                   + (f", peak RSS {max(rss.values()):.1f} MB" if rss else ""))
    bad = {rid: c for rid, c in outcome.robot_exit_codes.items() if c not in (0, None)}
    if bad and not outcome.error:
        typer.echo(f"warning: robot processes exited with codes {bad}", err=True)
    if outcome.error:
        typer.echo(f"error: {outcome.error}", err=True)
        typer.echo(f"  log (finalised, incomplete): {log}", err=True)
    elif outcome.exit_code:
        typer.echo(f"interrupted; the log is finalised and readable: {log}", err=True)
    raise typer.Exit(outcome.exit_code)


@command()
def run(
    config: ConfigArg,
    out: OutOpt = Path("run.mcap"),
    set_: SetOpt = None,
    seed: SeedOpt = None,
    delay_ms: DelayOpt = None,
    jitter_ms: JitterOpt = None,
    loss: LossOpt = None,
    mode: ModeOpt = None,
    speed: SpeedOpt = None,
    progress: ProgressOpt = True,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    force: ForceOpt = False,
) -> None:
    """Run a config as a real swarm: the world plus one OS process per robot over zenoh.

    Lockstep (default): same semantics and log as `simulate`, plus the transport's
    counters. Realtime (--mode realtime): paced to the wall clock; the log records each
    link's measured one-way latency. Exit code 0 when the run completes, 1 when a robot
    fails (named in the message), 130/143 when interrupted by Ctrl-C/SIGTERM (the log is
    still finalised).
    """
    from swarm.outputs import check_output

    cfg = _load(config, list(set_ or []) + mode_sets(mode, speed), seed, delay_ms,
                jitter_ms, loss)
    check_output(out, force=force, inputs=[(config, "the config file")])
    _serve(cfg, out, progress, spawn=True, live=live_options(live, live_port, live_host),
           force=force)


SecretOpt = Annotated[Path, typer.Option(
    "--secret", help="The run's secret file (secure runs, emulator.secure = true). `swarm "
    "world` creates it (mode 600) if it does not exist; copy it to the robots' machines "
    "over a safe channel and give it to `swarm robot --secret`.")]


def _tls(**files: Path | None) -> dict[str, str]:
    """zenoh TLS settings (short names) of the files given."""
    out = {}
    for name, path in files.items():
        if path is not None:
            if not path.is_file():
                raise SwarmError(f"--tls: {path}: no such file")
            out[name] = str(path)
    return out


@command()
def world(
    config: ConfigArg,
    out: OutOpt = Path("run.mcap"),
    listen: Annotated[str, typer.Option(
        help="Zenoh endpoint the world's router listens on; robots --connect to it. Across "
        "machines use tls/HOST:PORT with --tls-cert and --tls-key.")] = "tcp/127.0.0.1:7447",
    secret: SecretOpt = Path("swarm.secret"),
    run_id: Annotated[str | None, typer.Option(
        help="Run id shared with the robots (default: derived from the secret, or 'open' "
        "for an insecure run).")] = None,
    wait_s: Annotated[float, typer.Option(help="Seconds to wait for every robot.",
                                          callback=_bounded(0.0, 86400.0, open_low=True))
                      ] = 120.0,
    tls_cert: Annotated[Path | None, typer.Option(
        help="TLS: the world's certificate (PEM), for a tls/ endpoint.")] = None,
    tls_key: Annotated[Path | None, typer.Option(
        help="TLS: the world's private key (PEM).")] = None,
    set_: SetOpt = None,
    seed: SeedOpt = None,
    progress: ProgressOpt = True,
    live: LiveOpt = False,
    live_port: LivePortOpt = None,
    live_host: LiveHostOpt = None,
    force: ForceOpt = False,
) -> None:
    """Start only the world (a zenoh router), for robots started by hand (`swarm robot`)."""
    from swarm import security
    from swarm.outputs import check_output

    cfg = _load(config, set_, seed)
    serving = live_options(live, live_port, live_host)  # options checked before any file
    check_output(out, force=force, inputs=[(config, "the config file")])
    key = None
    if cfg.emulator.secure:
        if not secret.exists():
            security.write_secret_file(secret, security.new_secret())
            typer.echo(f"created the run's secret file {secret}: robots need it "
                       "(swarm robot --secret); copy it only over a safe channel", err=True)
        key = security.read_secret_file(secret)
    _serve(cfg, out, progress, spawn=False, listen=listen, run_id=run_id, wait_s=wait_s,
           secret=key, tls=_tls(listen_certificate=tls_cert, listen_private_key=tls_key),
           live=serving, force=force)


@command()
def robot(
    config: ConfigArg,
    id_: Annotated[int, typer.Option("--id", help="Id of the robot to run.")],
    connect: Annotated[list[str], typer.Option(
        help="Zenoh endpoint of the world, e.g. tcp/10.0.0.5:7447 (repeatable).")],
    secret: SecretOpt = Path("swarm.secret"),
    run_id: Annotated[str | None, typer.Option(
        help="Run id printed by `swarm world` (default: derived from the secret).")] = None,
    tls_ca: Annotated[Path | None, typer.Option(
        help="TLS: the certificate authority (PEM) that signed the world's certificate, for "
        "a tls/ endpoint.")] = None,
    set_: SetOpt = None,
    seed: SeedOpt = None,
) -> None:
    """Start one robot process by hand; it runs until the world stops or vanishes.

    It joins with the config, --set options and secret of the world: a robot whose
    config differs, or whose id another process already runs, is refused (exit 2)."""
    from agents.robot import default_run_id, read_secret, run_robot

    cfg = _load(config, set_, seed)
    key = read_secret(str(secret), cfg)
    code = run_robot(cfg, id_, list(connect), run_id or default_run_id(key), secret=key,
                     tls=_tls(root_ca_certificate=tls_ca))
    raise typer.Exit(code)


# ----------------------------------------------------------------------------- sweep
class _CellProgress:
    """Like _Progress, over a sweep's cells: a rich bar on stderr once it has run 1 s."""

    def __init__(self, enabled: bool):
        self.enabled, self.start, self.bar, self.task = enabled, time.perf_counter(), None, None

    def __call__(self, done: int, total: int, label: str) -> None:
        if not self.enabled or (self.bar is None and time.perf_counter() - self.start < 1.0):
            return
        if self.bar is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn("[bold]sweeping"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[cell]}"), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)
            self.task = self.bar.add_task("sweeping", total=total, cell="")
            self.bar.start()
        self.bar.update(self.task, completed=done, cell=label)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@command()
def sweep(
    config: ConfigArg,
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="CSV to write, one row per (delay, loss, seed) cell: delay_ms, "
        "loss, seed, engine, final_rms, peak_rms, settling_time_s (empty: never settles), "
        "links_lost, links_sent, events (warning-level link events), ok.",
        show_default=False)],
    delay_ms: Annotated[str | None, typer.Option(
        "--delay-ms", metavar="LIST", help="Comma-separated delays of every link, ms, each "
        ">= 0, e.g. 0,50,100,200 (default: the config's links.delay_ms).",
        show_default=False)] = None,
    loss: Annotated[str | None, typer.Option(
        "--loss", metavar="LIST", help="Comma-separated loss probabilities of every link, "
        "each in [0, 1], e.g. 0,0.1,0.3 (default: the config's links.loss).",
        show_default=False)] = None,
    seeds: Annotated[int, typer.Option(
        min=1, help="Runs per (delay, loss): seeds run.seed, run.seed+1, ..., "
        "run.seed+N-1 (run.seed after --set).")] = 1,
    engine: Annotated[Literal["inprocess", "emulator"], typer.Option(
        help="inprocess: one process, fast; emulator: the world plus one OS process per "
        "robot over zenoh, like `swarm run`.")] = "inprocess",
    set_: SetOpt = None,
    logs: Annotated[Path | None, typer.Option(
        "--logs", metavar="DIR", help="Keep every cell's MCAP log in DIR, named like "
        "d50_l0.1_s0.mcap for delay 50 ms, loss 0.1, seed 0 (default: the logs go to a "
        "temporary directory that is deleted).", show_default=False)] = None,
    plot: Annotated[Path | None, typer.Option(
        "--plot", metavar="PNG", help="Also write a heatmap PNG: x = loss, y = delay, "
        "mean final RMS over seeds and mean settling time (n/s: some seed never settles).",
        show_default=False)] = None,
    jobs: Annotated[int, typer.Option(
        min=1, help="Cells run at a time, each in its own worker process (runs are "
        "deterministic: the same rows as one job). On the emulator engine each cell is a "
        "whole swarm of processes; keep 1 there unless cores are plenty.")] = 1,
    progress: Annotated[bool, typer.Option(
        help="Show a progress bar over the cells on sweeps over 1 s.")] = True,
    force: ForceOpt = False,
) -> None:
    """Run a config over a grid of link delay x loss (x seeds) and tabulate it.

    Every cell is one run with links.delay_ms and links.loss set for every
    link (applied after --set, like --delay-ms/--loss of simulate). Prints, per
    (delay, loss), the mean final RMS over seeds and the mean settling time
    (RMS < record.settle_threshold; "-" when some seed never settles).
    Exit code 0 when every run completes, 1 when a run failed (ok = False and its
    error in the CSV), 130/143 when interrupted. Each row is written as its cell
    finishes, to <stem>.partial.csv, renamed to --out at the end; an interrupted or
    failed sweep keeps the rows done under the partial name.
    """
    from swarm.outputs import check_output, write_file
    from swarm.sweep import CsvRows, SweepInterrupted, heatmap, parse_values, table
    from swarm.sweep import sweep as run_sweep

    cfg = _load(config, set_)
    check_output(out, force=force, inputs=[(config, "the config file")])
    if plot is not None:
        check_output(plot, force=force, option="--plot", suffix=".png",
                     inputs=[(config, "the config file"), (out, "the --out CSV")])
    csv_rows = CsvRows(out, force=force)
    delays = (parse_values(delay_ms, "--delay-ms") if delay_ms is not None
              else [cfg.links.default.delay_ms])
    losses = (parse_values(loss, "--loss", high=1.0) if loss is not None
              else [cfg.links.default.loss])
    cells = len(delays) * len(losses) * seeds

    def many(n: int, one: str, more: str) -> str:
        return f"{n} {one if n == 1 else more}"

    typer.echo(f"sweeping {config.name} on the {engine} engine: "
               f"{many(len(delays), 'delay', 'delays')} x {many(len(losses), 'loss', 'losses')}"
               f" x {many(seeds, 'seed', 'seeds')} = {many(cells, 'run', 'runs')} of "
               f"{cfg.run.duration_s:g} s simulated", err=True)
    bar = _CellProgress(progress and sys.stderr.isatty())
    start = time.perf_counter()
    try:
        with StopFlag() as stop:
            rows = run_sweep(config, delays, losses, seeds, engine, list(set_ or []),
                             log_dir=logs, progress=bar, stop=lambda: bool(stop), jobs=jobs,
                             on_row=csv_rows.add, force=force)
    except SweepInterrupted as exc:
        bar.close()
        kept = csv_rows.keep()
        where = f"the rows done are in {kept}" if kept else "no run finished"
        typer.echo(f"interrupted after {len(exc.rows)} of {cells} runs; {where}", err=True)
        code = exc.exit_code
        raise typer.Exit(143 if stop.signum == signal.SIGTERM else code) from None
    except BaseException:
        kept = csv_rows.keep()
        if kept:
            typer.echo(f"the rows done ({csv_rows.count}) are in {kept}", err=True)
        raise
    finally:
        bar.close()
    wall = time.perf_counter() - start
    typer.echo(table(rows))
    typer.echo(f"wrote {csv_rows.finish()} ({len(rows)} rows, {wall:.1f} s wall)")
    if logs is not None:
        typer.echo(f"logs in {logs}")
    if plot is not None:
        title = (f"{cfg.name}: {engine} engine, {cfg.run.duration_s:g} s, "
                 f"{seeds} seed{'s' if seeds > 1 else ''}")
        thr = cfg.record.settle_threshold
        written = write_file(plot, lambda p: heatmap(rows, p, title, thr), force=force,
                             option="--plot")
        typer.echo(f"wrote {written}")
    failed = [r for r in rows if not r["ok"]]
    if failed:
        typer.echo(f"warning: {len(failed)} of {len(rows)} runs did not complete "
                   "(ok = False in the CSV)", err=True)
        raise typer.Exit(1)
