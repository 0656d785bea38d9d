"""scripts/experiments/table.py: the experiments' Markdown tables from hand-made ensemble
files, whose numbers are worked out here by hand; and its errors name the file."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TABLE = ROOT / "scripts" / "experiments" / "table.py"


def table(*args):
    """Runs table.py; returns (exit status, stdout, stderr)."""
    p = subprocess.run([sys.executable, str(TABLE), *map(str, args)], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def member(index, w0, all_s, x_s, v, f, recoveries=0):
    """One `hil ensemble` record with the fields the tables read."""
    return {"index": index, "seed": 7 + index, "omega0_rad_s": w0, "controller": "mpc",
            "detumble_x_s": x_s, "detumble_all_s": all_s, "final_rates_deg_s": [0.0, 0.0, 0.0],
            "peak_rates_deg_s": [1.0, 2.0, 3.0], "max_f_norm_no_switch": f, "min_v_am2": v,
            "frames_rejected": 0, "wall_time_s": 1.0, "recoveries": recoveries}


def write_lines(path, records):
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


W0, W1 = [0.1, 0.2, 0.3], [0.4, 0.5, 0.6]


def f32_dir(tmp_path):
    write_lines(tmp_path / "f32.jsonl", [member(0, W0, 3000.0, 1000.0, 0.1234, 1.5, 1),
                                         member(1, W1, 5000.0, 2000.0, 0.05, None)])
    # Written in another order (parallel members finish in any order): still the same members.
    write_lines(tmp_path / "f64_analytic.jsonl", [member(1, W1, None, 2500.0, 0.2, 2.25),
                                                  member(0, W0, 4000.0, 500.0, 0.3, 0.5, 2)])
    write_lines(tmp_path / "f64.jsonl", [member(0, W0, None, None, -0.01, 3.0),
                                         member(1, W1, None, None, 0.02, 4.0)])
    return tmp_path


def test_f32_table(tmp_path):
    code, out, err = table("f32", f32_dir(tmp_path), "--runs", 2, "--minutes", 250)
    assert code == 0, err
    assert out.splitlines() == [
        "2 members, 250 min each, same seeds (hil ensemble defaults: sigma 1e-3 rad/s)",
        "",
        "| MPC | detumbled | median s | min s | max s | x median s | recoveries | min v | max ‖F‖ no switch |",
        "|---|---|---|---|---|---|---|---|---|",
        # median of 3000 and 5000; ||F|| null (non-finite) is the largest, inf.
        "| f32, analytic (default) | 2/2 | 4000 | 3000 | 5000 | 1500 | 1 | 0.050 | inf |",
        "| f64, analytic | 1/2 | 4000 | 4000 | 4000 | 1500 | 2 | 0.200 | 2.250 |",
        "| f64, difference | 0/2 | - | nan | nan | - | 0 | -0.010 | 4.000 |",
    ]


def test_f32_members_must_match(tmp_path):
    d = f32_dir(tmp_path)
    write_lines(d / "f64.jsonl", [member(0, W0, None, None, 0.1, 1.0), member(1, W0, None, None, 0.1, 1.0)])
    code, out, err = table("f32", d, "--runs", 2, "--minutes", 250)
    assert code == 1 and out == ""
    assert "f64.jsonl: members differ from f32's" in err


def test_sweep_table(tmp_path):
    # 10, 20, 30 min; a trigger from v <= 0 and one from ||F|| > 10 (two members).
    write_lines(tmp_path / "s1.jsonl", [member(0, W0, 600.0, 1.0, 0.5, 1.0),
                                        member(1, W1, 1200.0, 1.0, -0.125, 2.0),
                                        member(2, W1, 1800.0, 1.0, 0.25, 11.0)])
    write_lines(tmp_path / "s2.jsonl", [member(0, W0, None, None, 0.001234, None)])
    code, out, err = table("sweep", tmp_path, "s1|tf_s = 20.0;n = 10", "s2|r2 = 0.1", "not_run|n = 5")
    assert code == 0, err
    assert out.splitlines()[2:] == [
        "| s1 | `tf_s = 20.0, n = 10` | 3/3 | 20 / 30 | 2 | -0.125 | 11 |",
        "| s2 | `r2 = 0.1` | 0/1 | - | 1 | 0.00123 | inf |",
    ]
    assert out.splitlines()[1] == "|---|---|---|---|---|---|---|"


def test_pwm_table(tmp_path):
    for c in ("mpc", "bdot"):
        for v in ("ideal", "pwm", "realistic", "noblank", "sensors"):
            st = {"runs": 4, "detumbled": 3, "fraction": 0.75, "median_s": 3600.0, "min_s": 3000.0,
                  "max_s": 6000.0, "x_detumbled": 4, "x_median_s": 60.0, "diverged": 0}
            if c == "bdot":
                st.update(detumbled=0, median_s=None, min_s=None, max_s=None, x_detumbled=0)
            (tmp_path / f"{c}_{v}.stats.json").write_text(json.dumps(st, indent=2))
            (tmp_path / f"{c}_{v}.wall_s").write_text("12645e-3\n")
    code, out, err = table("pwm", tmp_path)
    assert code == 0, err
    lines = out.splitlines()
    assert len(lines) == 2 + 10
    assert lines[0] == "| controller | hardware | all axes < 0.1 deg/s | median (range) min | w_x < 0.1 deg/s | wall time (s) |"
    assert lines[2] == "| mpc | ideal (paper) | 3/4 | 60.0 (50.0-100.0) | 4/4 | 13 |"
    assert lines[-1] == "| bdot | sensor errors only (no PWM, no coil field) | 0/4 | - | 0/4 | 13 |"


def test_errors_name_the_file(tmp_path):
    code, _, err = table("pwm", tmp_path)
    assert code == 1 and "mpc_ideal.stats.json: cannot read" in err and "Traceback" not in err
    d = f32_dir(tmp_path)
    (d / "f32.jsonl").write_text(json.dumps(member(0, W0, 1.0, 1.0, 0.1, 1.0)) + "\n{not json\n")
    code, _, err = table("f32", d, "--runs", 2, "--minutes", 250)
    assert code == 1 and "f32.jsonl:2: not a JSON line" in err and "Traceback" not in err
    (d / "f32.jsonl").write_text('{"index": 3, "failed": "panicked"}\n')
    code, _, err = table("f32", d, "--runs", 2, "--minutes", 250)
    assert code == 1 and "member 3 failed: panicked" in err
    rec = member(0, W0, 1.0, 1.0, 0.1, 1.0)
    del rec["min_v_am2"]
    write_lines(d / "f32.jsonl", [rec])
    code, _, err = table("f32", d, "--runs", 2, "--minutes", 250)
    assert code == 1 and "f32.jsonl: member 0 has no 'min_v_am2'" in err
