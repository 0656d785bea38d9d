#!/usr/bin/env python3
"""The Markdown tables of the experiments in scripts/experiments/, from `hil ensemble` output.

One helper for all three, so the reading of records and statistics (and their error
messages) is written once:

    table.py f32 DIR --runs N --minutes M   DIR/{f32,f64_analytic,f64}.jsonl (f32-ensemble)
    table.py sweep DIR NAME|KEYS ...        DIR/NAME.jsonl per setting (mpc-sweep)
    table.py pwm DIR                        DIR/{mpc,bdot}_VARIANT.stats.json + .wall_s
                                            (pwm-ensemble)

Inputs are the JSON lines `hil ensemble --out FILE` writes (one member a line, see
docs/OUTPUTS.md) and the statistics it prints on stdout. A missing or malformed file is an
error naming the file (exit status 1), never a traceback.
"""

import argparse
import json
import math
import pathlib
import statistics
import sys


class TableError(Exception):
    """A problem with an input file; the message names the file."""


def read_records(path):
    """The member records of one `hil ensemble` JSON-lines file, in file order.

    Failed members (`{"index", "failed", ...}` lines) have no results: they are an error, as
    a table over the others would silently count fewer members.
    """
    try:
        lines = pathlib.Path(path).read_text().splitlines()
    except OSError as e:
        raise TableError(f"{path}: cannot read: {e.strerror or e}") from None
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError as e:
            raise TableError(f"{path}:{number}: not a JSON line: {e}") from None
        if not isinstance(record, dict):
            raise TableError(f"{path}:{number}: expected a JSON object, got {line[:40]!r}")
        if "failed" in record:
            raise TableError(f"{path}:{number}: member {record.get('index')} failed: {record['failed']}")
        records.append(record)
    if not records:
        raise TableError(f"{path}: no member records")
    return records


def read_stats(path):
    """The statistics object `hil ensemble` printed (text before the first `{` is skipped)."""
    try:
        text = pathlib.Path(path).read_text()
    except OSError as e:
        raise TableError(f"{path}: cannot read: {e.strerror or e}") from None
    start = text.find("{")
    if start < 0:
        raise TableError(f"{path}: no statistics object (is it hil ensemble's stdout?)")
    try:
        return json.loads(text[start:])
    except ValueError as e:
        raise TableError(f"{path}: statistics are not JSON: {e}") from None


def read_number(path):
    """A file holding one number (the experiments' wall times)."""
    try:
        return float(pathlib.Path(path).read_text())
    except OSError as e:
        raise TableError(f"{path}: cannot read: {e.strerror or e}") from None
    except ValueError:
        raise TableError(f"{path}: expected one number") from None


def field(record, key, path):
    """record[key], or an error naming the file, the member and the key."""
    try:
        return record[key]
    except KeyError:
        raise TableError(f"{path}: member {record.get('index')} has no {key!r}") from None


def f_norm(record, path):
    """Largest ||F|| away from switches; null in a record when it went non-finite: inf, so it
    counts as a trigger and prints as inf."""
    value = field(record, "max_f_norm_no_switch", path)
    return math.inf if value is None else value


def markdown(header, rows):
    """A Markdown table: the header row, the separator, then the rows (lists of cells)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


F32_VARIANTS = [
    ("f32", "f32, analytic (default)"),
    ("f64_analytic", "f64, analytic"),
    ("f64", "f64, difference"),
]


def f32_table(out, runs, minutes):
    """f32-ensemble: one row per precision / Jacobian, over the same members."""
    rows, base = [], None
    for name, label in F32_VARIANTS:
        path = pathlib.Path(out) / f"{name}.jsonl"
        rs = read_records(path)
        members = sorted((field(r, "index", path), tuple(field(r, "omega0_rad_s", path))) for r in rs)
        if base is None:
            base = members
        elif members != base:
            raise TableError(f"{path}: members differ from f32's (not the same seeds)")
        done = [r["detumble_all_s"] for r in rs if field(r, "detumble_all_s", path) is not None]
        xs = [r["detumble_x_s"] for r in rs if field(r, "detumble_x_s", path) is not None]

        def med(v):
            return f"{statistics.median(v):.0f}" if v else "-"

        rows.append([
            label,
            f"{len(done)}/{len(rs)}",
            med(done),
            f"{min(done, default=math.nan):.0f}",
            f"{max(done, default=math.nan):.0f}",
            med(xs),
            str(sum(field(r, "recoveries", path) for r in rs)),
            f"{min(field(r, 'min_v_am2', path) for r in rs):.3f}",
            f"{max(f_norm(r, path) for r in rs):.3f}",
        ])
    header = ["MPC", "detumbled", "median s", "min s", "max s", "x median s", "recoveries",
              "min v", "max ‖F‖ no switch"]
    intro = f"{runs} members, {minutes} min each, same seeds (hil ensemble defaults: sigma 1e-3 rad/s)\n"
    return intro + "\n" + markdown(header, rows)


def sweep_table(out, settings):
    """mpc-sweep: one row per setting ("NAME|KEYS", KEYS ';'-separated TOML lines); a setting
    without a results file (not run yet) has no row."""
    rows = []
    for entry in settings:
        if "|" not in entry:
            raise TableError(f"setting {entry!r}: expected NAME|KEYS")
        name, keys = entry.split("|", 1)
        path = pathlib.Path(out) / f"{name}.jsonl"
        if not path.exists():
            continue
        rs = read_records(path)
        t = [r["detumble_all_s"] / 60 for r in rs if r.get("detumble_all_s") is not None]
        trig = sum(1 for r in rs if field(r, "min_v_am2", path) <= 0 or f_norm(r, path) > 10)
        med = f"{statistics.median(t):.0f} / {max(t):.0f}" if t else "-"
        rows.append([
            name,
            f"`{keys.replace(';', ', ')}`",
            f"{len(t)}/{len(rs)}",
            med,
            str(trig),
            f"{min(r['min_v_am2'] for r in rs):.3g}",
            f"{max(f_norm(r, path) for r in rs):.3g}",
        ])
    header = ["setting", "[mpc] keys", "detumbled", "median / max min",
              "members with a trigger (v <= 0 or \\|\\|F\\|\\| > 10)", "min v",
              "max \\|\\|F\\|\\| away from switches"]
    return markdown(header, rows)


PWM_VARIANTS = [
    ("ideal", "ideal (paper)"),
    ("pwm", "PWM + coil field + schedule, ideal sensors"),
    ("realistic", "realistic_pwm.toml (+ sensor errors)"),
    ("noblank", "realistic_pwm.toml without the schedule"),
    ("sensors", "sensor errors only (no PWM, no coil field)"),
]


def pwm_table(out):
    """pwm-ensemble: one row per controller and hardware variant, from the statistics."""

    def minutes(x):
        return "-" if x is None else f"{x/60:.1f}"

    rows = []
    for c in ("mpc", "bdot"):
        for v, label in PWM_VARIANTS:
            path = pathlib.Path(out) / f"{c}_{v}.stats.json"
            st = read_stats(path)
            wall = read_number(pathlib.Path(out) / f"{c}_{v}.wall_s")
            median = field(st, "median_s", path)
            rng = "-" if median is None else \
                f"{minutes(median)} ({minutes(field(st, 'min_s', path))}-{minutes(field(st, 'max_s', path))})"
            runs = field(st, "runs", path)
            rows.append([c, label, f"{field(st, 'detumbled', path)}/{runs}", rng,
                         f"{field(st, 'x_detumbled', path)}/{runs}", f"{wall:.0f}"])
    header = ["controller", "hardware", "all axes < 0.1 deg/s", "median (range) min",
              "w_x < 0.1 deg/s", "wall time (s)"]
    return markdown(header, rows)


def main(argv):
    """Parses the command line, prints the table; exit status 1 on a bad input file."""
    p = argparse.ArgumentParser(prog="table.py", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="table", required=True)
    f32 = sub.add_parser("f32", help="scripts/experiments/f32-ensemble's table")
    f32.add_argument("dir")
    f32.add_argument("--runs", type=int, required=True, help="members (the table's first line)")
    f32.add_argument("--minutes", required=True, help="simulated minutes (the table's first line)")
    sweep = sub.add_parser("sweep", help="scripts/experiments/mpc-sweep's table")
    sweep.add_argument("dir")
    sweep.add_argument("settings", nargs="*", metavar="NAME|KEYS")
    pwm = sub.add_parser("pwm", help="scripts/experiments/pwm-ensemble's table")
    pwm.add_argument("dir")
    a = p.parse_args(argv)
    try:
        if a.table == "f32":
            print(f32_table(a.dir, a.runs, a.minutes))
        elif a.table == "sweep":
            print(sweep_table(a.dir, a.settings))
        else:
            print(pwm_table(a.dir))
    except TableError as e:
        print(f"table.py: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
