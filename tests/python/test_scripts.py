"""scripts/: every entry is named in the README's list, and the scripts that take options
share one style (help from the header, an unknown option or positional argument is an error
with the usage, exit status 2). Only the option parsing runs here: each script stops before
it builds or runs anything."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"

OPTION_SCRIPTS = [
    "experiments/bias-budget",
    "experiments/estimator-ensemble",
    "experiments/f32-ensemble",
    "experiments/mpc-sweep",
    "experiments/pwm-ensemble",
    "reproduce",
    "bench",
    "mcu-loop",
]


def entries(folder):
    """The files and folders of a scripts folder, without Python's caches and dotfiles."""
    return sorted(e for e in os.listdir(folder) if e != "__pycache__" and not e.startswith("."))


def test_readme_names_every_script():
    readme = (ROOT / "README.md").read_text()
    missing = [f"scripts/{e}" for e in entries(SCRIPTS) if f"`scripts/{e}" not in readme]
    # The experiments by path, their helpers at least by name.
    missing += [f"scripts/experiments/{e}" for e in entries(SCRIPTS / "experiments")
                if f"`scripts/experiments/{e}`" not in readme and f"`{e}`" not in readme]
    assert not missing, f"README.md's script list does not name: {', '.join(missing)}"


def run(script, *args):
    return subprocess.run([str(SCRIPTS / script), *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=30)


@pytest.mark.parametrize("script", OPTION_SCRIPTS)
def test_help_is_the_header(script):
    p = run(script, "--help")
    assert p.returncode == 0, p.stderr
    header = []
    for line in (SCRIPTS / script).read_text().splitlines()[1:]:
        if not line.startswith("#"):
            break
        header.append(line[2:] if line.startswith("# ") else line[1:])
    assert p.stdout.splitlines() == header
    assert f"  scripts/{script} [" in p.stdout
    assert "issue " not in p.stdout.lower(), "a header names a tracker issue"


@pytest.mark.parametrize("script", OPTION_SCRIPTS)
@pytest.mark.parametrize("args, says", [
    (["--bogus"], "unknown option --bogus"),
    (["8"], "unexpected argument 8"),
    (["--out"], "--out needs a value"),
])
def test_bad_options_are_errors_with_the_usage(script, args, says):
    p = run(script, *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert says in p.stderr
    assert f"  scripts/{script} [" in p.stderr
    assert p.stdout == ""


@pytest.mark.parametrize("script, args, says", [
    ("experiments/f32-ensemble", ["--runs", "0"], "--runs needs a whole number > 0, got '0'"),
    ("experiments/pwm-ensemble", ["--minutes", "ten"], "--minutes needs a number > 0, got 'ten'"),
    ("experiments/mpc-sweep", ["--only", "no_such_setting"], "--only: no setting named 'no_such_setting'"),
    ("mcu-loop", ["--controller", "pid"], "--controller bdot|mpc|both, got 'pid'"),
])
def test_bad_values_are_errors(script, args, says):
    p = run(script, *args)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert says in p.stderr
