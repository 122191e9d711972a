"""Human-readable tables: the console every verb prints them on, and ``fleet run``'s summaries."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from fleet.logs.info import LogInfo
from fleet.logs.outcome import Summary
from fleet.protocol import REJECTED_PREFIX, is_rejected_topic
from fleet.scenario import Scenario


UNWRAPPED = 100_000  # columns of a console that is no terminal: a row is printed whole


def console(stderr: bool = False, min_width: int = 0) -> Console:
    """The console tables are printed on: a terminal's width (at least ``min_width``); elsewhere —
    a pipe, a file — rows are printed whole, so that ``fleet ps | grep usv/B`` finds them."""
    terminal = Console(stderr=stderr)
    return Console(stderr=stderr, width=max(terminal.width, min_width) if terminal.is_terminal else UNWRAPPED)


def _mm(v: float) -> str:
    return f"{v * 1e3:.1f}"


def print_summary(console: Console, sc: Scenario, s: Summary, log: Path, ended_by: str = "world finished",
                  log_state: str = "complete") -> None:
    console.print(f"[bold]{escape(sc.name)}[/bold] ({escape(s.kind)}), {s.duration:.1f} s simulated — "
                  f"{'[green]goal met[/green]' if s.ok else '[red]goal not met[/red]'}", highlight=False)
    if ended_by != "world finished" or log_state != "complete":
        console.print(f"[yellow]ended: {ended_by}; log {log_state}[/yellow]", highlight=False)
    if s.world_error is not None:
        console.print(f"[red]ended by a {escape(s.reason or 'failure')}: {escape(s.world_error)}[/red]", highlight=False)
    by_brain: dict[str, list[str]] = {}
    for v, b in s.brains.items():
        by_brain.setdefault(b, []).append(v)
    console.print("brains: " + "; ".join(f"{b} ({' '.join(vs)})" for b, vs in by_brain.items()), highlight=False)
    for f in s.brain_errors:
        console.print(f"[red]brain {escape(f.brain)} of vessel {f.vessel} failed at t = {f.t:.1f} s "
                      f"(tick {f.tick}): {escape(f.error)}: {escape(f.message)}[/red]", highlight=False)
    if s.attempts:
        t = Table(title="Docking attempts (errors over the steady part of the line, after the first 5 s)")
        for col in ("vessel", "try", "start s", "|x| mm", "|y| mm", "|ψ| °", "port mm",
                    "captured", "solve ms", "p99 ms"):
            t.add_column(col, justify="right", no_wrap=True, overflow="fold")
        for a in s.attempts:
            t.add_row(a.vessel, str(a.attempt), f"{a.start:.1f}", _mm(a.max_err_x), _mm(a.max_err_y),
                      f"{a.max_err_psi_deg:.3f}", _mm(a.port_error), "yes" if a.captured else "no",
                      f"{a.solve_ms_median:.2f}", f"{a.solve_ms_p99:.2f}")
        console.print(t)
    if s.figures or s.task_error:
        console.print(task_table(s.kind, s.figures, s.task_error))
    if len(sc.ids) > 1 and (sc.docking is None or sc.docking.order is not None):
        t = Table(title="Formation")
        t.add_column("figure")
        t.add_column("value", justify="right")
        ttf = "not reached" if s.time_to_formation is None else f"{s.time_to_formation:.1f} s"
        t.add_row(f"time to formation (all within {sc.formation.tolerance:g} m of their slots)", ttf)
        if s.min_distance is not None:
            pair = "–".join(s.min_distance_pair)
            t.add_row(f"minimum centre distance (safe {sc.formation.safe_distance:g} m)",
                      f"{s.min_distance:.3f} m ({pair})")
        t.add_row("near misses", str(s.near_misses))
        t.add_row("collisions", str(s.collisions))
        console.print(t)
    if s.kind == "mission":
        t = Table(title="Mission timeline")
        for col in ("vessel", "phases (start–end s)", "attempts", "outcome"):
            t.add_column(col)
        for tl in s.timeline:
            phases = ", ".join(f"{p.phase}{p.attempt if p.phase in ('docking', 'returning') else ''} "
                               f"{p.start:.0f}–{p.end:.0f}" for p in tl.phases)
            t.add_row(tl.vessel, phases, str(tl.attempts), tl.outcome)
        console.print(t)
    extra = {k: v for k, v in (("late_cmd", s.late_cmds), ("bad_message", s.bad_messages),
                               ("vessel_lost", s.events.get("vessel_lost", 0))) if v}
    if extra:
        console.print("[yellow]" + ", ".join(f"{k}: {v}" for k, v in extra.items()) + "[/yellow]")
    console.print(f"log: {log} ({log_state})", highlight=False)


def figure_text(value) -> str:
    """A task's figure as printed: numbers to 3 significant decimals, lists joined, None as —."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, list):
        return " ".join(figure_text(v) for v in value) or "none"
    return str(value)


def task_table(kind: str, figures: dict, error: str | None = None) -> Table:
    """The task's figures (as the world's referee gave them at the end of the run)."""
    t = Table(title=f"Task {kind}")
    t.add_column("figure")
    t.add_column("value", justify="right", overflow="fold")
    for name, value in figures.items():
        t.add_row(escape(name), escape(figure_text(value)))
    if error is not None:
        t.add_row("[red]task error[/red]", escape(error))
    return t


def print_log_info(console: Console, summary: LogInfo) -> None:
    """``fleet bag info``'s tables: the log's overview, its channels, its vessels and its events."""
    overview = Table.grid(padding=(0, 2))
    overview.add_column(style="bold", no_wrap=True)
    overview.add_column(overflow="fold")
    span = "—" if summary.start_s is None else f"{summary.start_s:.3f} s … {summary.end_s:.3f} s"
    for label, value in (
        ("file", str(summary.path)), ("run", summary.run or "?"), ("scenario", summary.scenario_name or "?"),
        ("time", span), ("duration", f"{summary.duration_s:.3f} s"), ("messages", str(summary.message_count)),
        ("compression", _compression(summary)), ("excluded", _excluded(summary)),
        ("brains", _brains(summary)),
        ("task", escape(f"{summary.task or '?'}{_origin(summary.task_record)}: ") + (
            "not ended" if summary.goal_met is None else "goal met" if summary.goal_met else "goal not met")),
        ("mission complete", "yes" if summary.mission_complete else "no"),
        ("bad messages", _bad_messages(summary)),
        ("truncated", f"[red]yes[/]: {summary.truncation_note}" if summary.truncated else "no"),
        ("trailing bytes", f"[red]{summary.trailing_bytes}[/] after the footer: not part of the log"
         if summary.trailing_bytes else "none"),
        ("undecodable", "[red]" + escape(", ".join(f"{t} ×{n}" for t, n in summary.undecodable.items())) + "[/]"
         if summary.undecodable else "none"),
    ):
        overview.add_row(label, value)
    console.print(overview)
    if summary.figures:
        console.print(task_table(summary.task or "?", summary.figures))

    channels = Table(title="Channels", title_justify="left")
    for column in ("topic", "encoding", "schema"):
        channels.add_column(column)
    channels.add_column("messages", justify="right")
    for c in summary.channels:
        channels.add_row(c.topic, c.message_encoding, c.schema_name or "—", str(c.count))
    console.print(channels)

    if summary.vessels:
        vessels = Table(title="Vessels", title_justify="left")
        vessels.add_column("vessel")
        for column in ("attempts", "failed", "latched", "abandoned", "collisions", "near misses"):
            vessels.add_column(column, justify="left" if column == "latched" else "right")
        for v in summary.vessels:
            latched = "—"
            if v.latched_t is not None:
                latched = f"to {v.latched_to or '?'} #{v.latched_attempt or '?'} t={v.latched_t:.1f}s"
                latched += f" (×{v.latches})" if v.latches > 1 else ""
            vessels.add_row(v.vessel + (" [red](lost)[/]" if v.lost else ""), str(v.attempts_started),
                            str(v.attempts_failed), latched, "yes" if v.docking_abandoned else "no",
                            str(v.collisions), str(v.near_misses))
        console.print(vessels)
    if summary.event_counts:
        console.print("events: " + ", ".join(f"{k} {n}" for k, n in sorted(summary.event_counts.items())))


def _brains(summary: LogInfo) -> str:
    """Each vessel's brain, where it came from and its parameters (or that the log does not say)."""
    if summary.brains is None:
        return "not recorded"
    lines = []
    for vessel, b in summary.brains.items():
        params = ", ".join(f"{k}={json.dumps(v)}" for k, v in (b.get("params") or {}).items())
        lines.append(f"{vessel}: {b['name']}{_origin(b)}" + (f" {{{params}}}" if params else ""))
    return escape("\n".join(lines))


def _origin(record: dict | None) -> str:
    """Where a plug-in came from, as `` (package version)`` or `` (source)``, from its record."""
    if not record:
        return ""
    origin = f"{record.get('package')} {record.get('version')}" if record.get("package") else record.get("source")
    return f" ({origin})" if origin else ""


def _bad_messages(summary: LogInfo) -> str:
    """How many messages the world rejected, and how many of them the log keeps apart."""
    kept = sum(c.count for c in summary.channels if is_rejected_topic(c.topic))
    return f"{summary.bad_messages}" + (f" ({kept} kept apart on {REJECTED_PREFIX}<key>)" if kept else "")


def _compression(summary: LogInfo) -> str:
    """The chunks' compression as the chunk records say, and the recording record if it differs."""
    chunks = summary.chunk_compression
    text = ", ".join(f"{c} ({n} chunk{'s' if n != 1 else ''})" for c, n in sorted(chunks.items())) or "— (no chunks)"
    claimed = summary.recorded_compression
    if claimed is not None and set(chunks) - {claimed}:
        text += f" [red](the recording record says {escape(claimed)})[/]"
    return text


def _excluded(summary: LogInfo) -> str:
    """The patterns whose channels the world did not record; whether the log says."""
    if summary.excluded is None:
        return "[yellow]not said[/] (the log has no recording record)"
    if not summary.excluded:
        return "nothing"
    return f"[yellow]{escape(', '.join(summary.excluded))}[/]: channels matching were not recorded"
