#!/usr/bin/env python3
"""Outside reader of a teleop MCAP recording, with the `mcap` package
(tests/requirements.txt), not with teleop's own code.

    check_mcap.py FILE.mcap --recording-md RECORDING.md [--truncated]
                  [--sides leader,follower] [--simulated] [--lockstep]
                  [--min-seconds S] [--print-last-time]

Checks that the file opens; that every channel RECORDING.md lists for the
sides present is in it, with a JSON schema and messages that parse; and that
each side's tick count matches the time its ticks span within 1 %.
With --truncated the file may end without a footer (a killed writer): it is
read as a stream, chunk after chunk, up to the first incomplete record, which
is what the `mcap` package's NonSeekingReader does with log_time_order=False
(make_reader would pick the SeekingReader, which needs the summary at the end
of the file; in log-time order the NonSeekingReader yields nothing before the
end). The cut shows as RecordLengthLimitExceeded: the unfinished chunk still
has the writer's placeholder length, 2^64 - 1.
Prints one JSON line of what it found; exits 1 with the reason otherwise.
"""
import argparse
import json
import re
import sys

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader


def documented_channels(md_path):
    """Topics in RECORDING.md's channel table: rows like | `/{side}/joints` | ..."""
    text = open(md_path, encoding="utf-8").read()
    rows = re.findall(r"^\|\s*`/\{side\}/([a-z_]+)`\s*\|([^|]*)\|", text, re.M)
    if not rows:
        sys.exit(f"{md_path}: no channel table (rows like | `/{{side}}/joints` | ...)")
    return [(name, "simulated" in when) for name, when in rows]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--recording-md", required=True)
    ap.add_argument("--truncated", action="store_true")
    ap.add_argument("--sides", default="leader,follower")
    ap.add_argument("--simulated", action="store_true", help="ground truth expected")
    ap.add_argument("--lockstep", action="store_true", help="teleop sim: no link, no events")
    ap.add_argument("--min-seconds", type=float, default=0.0)
    args = ap.parse_args()
    sides = args.sides.split(",")

    counts = {}
    schemas = {}
    ticks = {s: [] for s in sides}
    periods = {}
    ended_early = None
    with open(args.file, "rb") as f:
        if args.truncated:
            # In file order: in log-time order the reader holds everything
            # back until the end, and the cut loses it all.
            it = NonSeekingReader(f).iter_messages(log_time_order=False)
        else:
            it = make_reader(f).iter_messages()
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                break
            except (EndOfFile, McapError, EOFError) as e:
                if not args.truncated:
                    raise
                ended_early = f"{type(e).__name__}: {e}"
                break
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if schema is not None:
                schemas[topic] = (schema.encoding, json.loads(schema.data))
            data = json.loads(message.data)
            side, _, name = topic.strip("/").partition("/")
            if name == "timing" and side in ticks:
                ticks[side].append((message.log_time, data["tick"], data["skipped"], data["lateness_us"]))
            if name == "session":
                periods[side] = data["period_s"]

    problems = []
    for side in sides:
        for name, simulated_only in documented_channels(args.recording_md):
            topic = f"/{side}/{name}"
            if simulated_only and not args.simulated:
                continue
            if name in ("link", "link_stats", "events", "gains") and args.lockstep:
                continue  # the lockstep simulator has no link, no operator, no run-time gains
            if counts.get(topic, 0) == 0:
                problems.append(f"no message on {topic}")
            elif schemas.get(topic, ("", None))[0] != "jsonschema":
                problems.append(f"{topic} has no jsonschema schema")
    report = {"messages": sum(counts.values()), "channels": len(counts), "ended_early": ended_early}
    for side in sides:
        t = ticks[side]
        if len(t) < 2 or side not in periods:
            problems.append(f"{side}: no ticks or no session")
            continue
        span = (t[-1][0] - t[0][0]) * 1e-9
        expected = span / periods[side] + 1
        # Time the loop itself gave up: a tick later than a period makes the
        # pacer resynchronise (its `skipped` count grows), and the deadlines
        # its lateness covered, `lateness / period`, pass with no tick. A
        # record the recording lost changes neither, so it still shows as
        # missing.
        period_us = periods[side] * 1e6
        not_run = sum(b[3] / period_us for a, b in zip(t, t[1:]) if b[2] > a[2])
        gaps = [(a[1], b[1]) for a, b in zip(t, t[1:]) if b[1] != a[1] + 1]
        report[side] = {"ticks": len(t), "span_s": span, "expected_ticks": expected,
                        "not_run": not_run, "first_ns": t[0][0], "last_ns": t[-1][0],
                        "first_tick": t[0][1], "last_tick": t[-1][1]}
        if gaps:
            problems.append(f"{side}: tick numbers jump {gaps[:5]} ({len(gaps)} gaps): records lost")
        if abs(len(t) + not_run - expected) > 0.01 * expected:
            problems.append(f"{side}: {len(t)} ticks (+{not_run:.0f} the loop did not run) over {span:.3f} s, "
                            f"expected {expected:.0f} within 1 %")
        if span < args.min_seconds:
            problems.append(f"{side}: ticks span {span:.3f} s < {args.min_seconds}")
    print(json.dumps(report))
    if problems:
        sys.exit("; ".join(problems))


if __name__ == "__main__":
    main()
