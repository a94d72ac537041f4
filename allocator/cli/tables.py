"""The command line's tables: the study summary and the task header, as aligned text."""

from __future__ import annotations

from typing import Any


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header)] + [fmt.format(*r) for r in rows])


def summary_table(summary: dict[str, dict[str, float | None]],
                  certified: dict[str, dict[str, int]] | None = None, n: int = 0) -> str:
    """The study summary as an aligned text table.

    ``certified`` ({method: {claimed, certified}}, `allocator.study.certificate_counts`)
    adds the samples at which each method's answer is certified, out of ``n``;
    unbounded (+inf) and infeasible (NaN) samples are counted in columns of their own.
    A line under the table names the methods certified at no sample: their values are
    what they claim, not what the team can do.
    """
    def f(x: float | None, digits: int = 4) -> str:
        return "—" if x is None else f"{x:.{digits}f}"

    certified = certified or {}
    rows = []
    for name, s in summary.items():
        unb, inf = int(s.get("unbounded") or 0), int(s.get("infeasible") or 0)
        values = [f(s["min"]), f(s["mean"]), f(s["max"]), f(s["t_at_min"], 3)]
        if s["min"] is None and unb:
            values = ["+inf", "+inf", "+inf", "—"] if not inf else values
        c = certified.get(name)
        rows.append([name, *values, "—" if c is None else f"{c['certified']}/{n}",
                     str(unb), str(inf)])
    table = _table(rows, ["metric", "min", "mean", "max", "t_at_min [s]", "certified",
                          "unbounded", "infeasible"])
    never = [name for name in summary if n and (c := certified.get(name)) is not None
             and c["certified"] == 0]
    if never:
        table += (f"\nnever certified: {', '.join(never)}: each value is a claim, not a "
                  "capability (its own allocation breaks a torque limit, the object's "
                  "balance or a contact wherever it claims)")
    return table


def task_header(scenario: Any, samples: int) -> str:
    """``name: S samples, planar (d = 3), N arms`` (and whose torque limits are the URDF's)."""
    space = "planar (d = 3)" if scenario.d == 3 else "spatial (d = 6)"
    head = f"{scenario.name}: {samples} samples, {space}, {len(scenario.arms)} arms"
    head += _limits_part(scenario, "torque limits: URDF effort",
                         lambda a: a.torque_limit is None and a.torque_range is None)
    head += _limits_part(scenario, "torque range", lambda a: a.torque_range is not None)
    head += _limits_part(scenario, "torque falls with speed (no-load speed ω₀)",
                         lambda a: a.no_load_speed is not None)
    for kind in ("point", "soft"):
        head += _limits_part(scenario, f"{kind} contacts",
                             lambda a, k=kind: a.contact is not None and a.contact.kind == k)
    sides = [a.contact.cone_sides for a in scenario.arms if a.contact is not None]
    if sides and scenario.d == 6:  # the LPs' cone in space, a certified lower bound
        head += (f" (λ*, u*: the pyramid of {max(sides)} faces inscribed in each friction "
                 f"cone, a lower bound of the exact cone's)")
    return head


def _limits_part(scenario: Any, what: str, has: Any) -> str:
    """``; what`` for every arm, ``; what for a, b`` for some, "" for none."""
    names = [a.name for a in scenario.arms if has(a)]
    if not names:
        return ""
    return f"; {what}" if len(names) == len(scenario.arms) else \
        f"; {what} for {', '.join(names)}"


def slip_lines(contacts: dict | None) -> list[str]:
    """One line per method whose allocation leaves a contact (`study.slip_summary`)."""
    lines = []
    for m, arms in (contacts or {}).items():
        parts = []
        for arm, a in arms.items():
            spans = ", ".join(f"{t0:.2f}–{t1:.2f}" if t1 > t0 else f"{t0:.2f}"
                              for t0, t1 in a["spans_s"])
            more = f" (+{a['more_spans']} more)" if a["more_spans"] else ""
            parts.append(f"{arm} at t = {spans} s{more} ({a['samples']} samples)")
        lines.append(f"{m}: its allocation leaves a contact (slips): {'; '.join(parts)}; "
                     f"not certified there")
    return lines


def clearance_line(c: dict) -> str:
    """Whether the team can follow the path (`arms.collision.Clearance.summary`), or ""."""
    if c.get("first_collision"):
        first = c["first_collision"]
        return (f"COLLISION: {first['pair']} at t = {first['t']:.3f} s ({c['collisions']} "
                f"samples); no capability is certified where bodies intersect")
    if "min_m" in c:
        return (f"clearance: {1e3 * c['min_m']:.1f} mm at t = {c['t_at_min']:.3f} s "
                f"({c['pair']}), no collision ({c['pairs']} body pairs checked)")
    return ""


def unchecked_line(c: dict) -> str:
    """The arms whose collisions were not checked (no collision geometry), or ""."""
    arms = c.get("unchecked") or []
    if not arms:
        return ""
    return (f"collisions not checked for {', '.join(arms)}: "
            f"{'its URDF has' if len(arms) == 1 else 'their URDFs have'} no collision geometry")
