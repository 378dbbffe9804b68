"""A swarm run's outcome in a few figures: one summary body, shown as the terminal table,
as one line (`--quiet`) or as JSON (`--json`)."""
from __future__ import annotations

import math
from collections import Counter
from typing import Any


def live_robots_agree(report: dict) -> bool:
    """Every live robot's final view names the same winners as every other: the auction
    had converged. With a radio that reaches only some robots, within each group that hears
    each other over hops at the end (`final_components`), on what the group's robots hold:
    what a robot out of reach holds, a group can neither confirm nor take back."""
    views = {v["agent"]: v["winners"] for v in report["final_views"]}
    if report.get("radio", "full") == "full":
        first = next(iter(views.values()), None)
        return all(v == first for v in views.values())
    for group in report["final_components"]:
        inside = set(group)
        held = [{j: w for j, w in views[r].items() if w in inside} for r in group]
        if any(h != held[0] for h in held):
            return False
    return True


def summarize(report: dict) -> dict[str, Any]:
    """The figures a reader checks first, from a gcbha.report/1."""
    ex, st = report["execution"], report["stats"]
    pieces_of: Counter = Counter()
    for e in ex["delivered"] + ex["missed"] + ex["open"]:
        pieces_of[e["task"]] += 1
    done: Counter = Counter(e["task"] for e in ex["delivered"])
    consensus = st["consensus_at"]
    flow = order_flow(report, pieces_of)
    return {
        "algorithm": report["algorithm"],
        "scenario": report["scenario"],
        "orders": len(pieces_of),
        "orders_delivered": sum(1 for t, n in pieces_of.items() if done[t] == n),
        "pieces": sum(pieces_of.values()),
        "pieces_delivered": len(ex["delivered"]),
        "pieces_on_time": sum(1 for e in ex["delivered"] if not e["late"]),
        "pieces_missed": len(ex["missed"]),
        "missed_by_reason": dict(Counter(e["reason"] for e in ex["missed"]).most_common()),
        "pieces_open": len(ex["open"]),
        "delivered_twice": len(report["duplicates"]),
        "conflicts": st["conflicts"],
        "live_robots_agree": live_robots_agree(report),
        "radio": report.get("radio", "full"),
        "groups_at_end": len(report.get("final_components") or [1]),
        "messages_received": st.get("delivered", 0),
        "first_consensus_at": None if consensus is None else round(consensus, 1),
        "total_score": round(st["total_score"], 1),
        "path_length_predicted": round(ex["predicted_length"]),
        "path_length_actual": ex["actual_length"],
        "messages_sent": st.get("sent", 0),
        "messages_lost": st.get("lost", 0),
        "dropped": sum(st["dropped"].values()),
        "rejected": sum(report.get("rejected", {}).values()),
        "deaths": list(report.get("deaths", [])),
        "cut_off": list(report.get("cut_off", [])),
        "loop_lag": st.get("loop_lag"),
        **flow,
        "swarm_time": round(st["end_time"], 1),
        "wall_s": round(st["wall_s"], 1),
    }


def order_flow(report: dict, pieces_of: Counter) -> dict[str, Any]:
    """The figures of orders that arrive over time: throughput (orders delivered whole per
    time unit of the run), the share of orders delivered whole and on time, and the latency
    from an order's release (its first announcement) to the pickup of each of its pieces."""
    ex, end = report["execution"], report["stats"]["end_time"]
    released = {int(k): v for k, v in report.get("orders", {}).get("released", {}).items()}
    whole: Counter = Counter(e["task"] for e in ex["delivered"])
    in_time: Counter = Counter(e["task"] for e in ex["delivered"] if not e["late"])
    done = sum(1 for t, n in pieces_of.items() if whole[t] == n)
    on_time = sum(1 for t, n in pieces_of.items() if in_time[t] == n)
    waits = sorted(e["pickup"] - released[e["task"]] for e in ex["delivered"]
                   if e.get("pickup") is not None and e["task"] in released)
    return {
        "mode": report.get("orders", {}).get("mode", "batch"),
        "throughput": round(done / end, 3) if end > 0 else None,
        "orders_on_time": on_time,
        "on_time_share": round(on_time / len(pieces_of), 3) if pieces_of else None,
        "pickup_latency_mean": round(sum(waits) / len(waits), 1) if waits else None,
        "pickup_latency_p95": round(percentile(waits, 0.95), 1) if waits else None,
    }


def percentile(sorted_values: list[float], q: float) -> float:
    """The nearest-rank percentile (the value at or below which a share `q` lies)."""
    rank = max(1, math.ceil(q * len(sorted_values)))
    return sorted_values[rank - 1]


def one_line(s: dict[str, Any]) -> str:
    """`--quiet`: the outcome in one line."""
    line = (f"delivered {s['pieces_delivered']}/{s['pieces']} pieces ({s['pieces_on_time']} on "
            f"time; {s['orders_delivered']}/{s['orders']} orders whole), missed "
            f"{s['pieces_missed']}, open {s['pieces_open']}, conflicts {s['conflicts']}, "
            f"live robots {'agree' if s['live_robots_agree'] else 'DISAGREE'}")
    if s["mode"] == "online":
        line += (f"; {_or_dash(s['throughput'], '.3f')} orders/time unit, "
                 f"{s['orders_on_time']} of {s['orders']} orders on time, pickup latency "
                 f"{_or_dash(s['pickup_latency_mean'], '.1f')} mean / "
                 f"{_or_dash(s['pickup_latency_p95'], '.1f')} p95")
    if s["deaths"]:
        line += f", {len(s['deaths'])} died"
    if s["loop_lag"] and not s["loop_lag"]["kept_up"]:
        line += f", machine overloaded ({s['loop_lag']['late_share']:.1%} of loop wake-ups late)"
    return line


def rows(s: dict[str, Any]) -> list[tuple[str, str]]:
    """The terminal table's rows."""
    out = [
        ("orders delivered whole", f"{s['orders_delivered']} of {s['orders']}"),
        ("pieces delivered (on time)", f"{s['pieces_delivered']} of {s['pieces']} "
                                       f"({s['pieces_on_time']})"),
        ("pieces missed", str(s["pieces_missed"])),
    ]
    out.insert(1, ("orders delivered whole on time", f"{s['orders_on_time']} of {s['orders']}"
                   f" ({_or_dash(s['on_time_share'], '.1%')})"))
    out += [(f"  {reason}", str(n)) for reason, n in s["missed_by_reason"].items()]
    consensus = s["first_consensus_at"]
    out += [
        ("pieces open", str(s["pieces_open"])),
        ("delivered twice", str(s["delivered_twice"])),
        ("total score (Eq. 9, actual times)", f"{s['total_score']:.1f}"),
        ("path length predicted / actual", f"{s['path_length_predicted']} / "
                                           f"{s['path_length_actual']}"),
        ("throughput (orders delivered whole / time unit)", _or_dash(s["throughput"], ".3f")),
        ("latency release -> pickup, mean / p95",
         f"{_or_dash(s['pickup_latency_mean'], '.1f')} / "
         f"{_or_dash(s['pickup_latency_p95'], '.1f')}"),
        ("conflicts", str(s["conflicts"])),
        ("live robots agree" + ("" if s["radio"] == "full" else
                                f" (in each of {s['groups_at_end']} groups in reach at the end)"),
         "yes" if s["live_robots_agree"] else "NO"),
        *([] if s["radio"] == "full" else [("radio", s["radio"])]),
        ("first consensus at (time units)", "never" if consensus is None else f"{consensus:.1f}"),
        ("messages sent / lost", f"{s['messages_sent']} / {s['messages_lost']}"),
        ("dropped / rejected by the observer", f"{s['dropped']} / {s['rejected']}"),
        ("swarm time / wall time", f"{s['swarm_time']:.1f} / {s['wall_s']:.1f} s"),
    ]
    lag = s["loop_lag"]
    if lag:
        out.append(("robot loops late by over half a tick / worst",
                    f"{lag['late_share']:.1%} / {lag['worst_s']:.2f} s"))
    if s["deaths"]:
        out.append(("died", "; ".join(s["deaths"])))
    if s["cut_off"]:
        out.append(("cut off at the end (the others believed them dead)",
                    ", ".join(map(str, s["cut_off"]))))
    return out


def _or_dash(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)
