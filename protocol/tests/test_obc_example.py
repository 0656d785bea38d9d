"""The OBC guide's cantools example (docs/examples/encode_dipole.py) makes the golden frames.

The guide includes the example verbatim (checked here, so they cannot drift), and its bytes,
CRC and counter included, must equal scripts/golden_vectors.py's independent derivation for
every DipoleCommand case there: negative m_x, +-m_max, rounding, safe mode (enable = 0),
saturation of the i32 code, several counters. protocol/tests/golden.rs holds the Rust encoder
to the same vectors.
"""
import importlib.util, pathlib, random, re, subprocess, sys
import cantools
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "docs" / "examples" / "encode_dipole.py"
GUIDE = ROOT / "docs" / "OBC_GUIDE.md"


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


golden = load("golden_vectors", ROOT / "scripts" / "golden_vectors.py")
example = load("encode_dipole", EXAMPLE)


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(ROOT / "protocol" / "qli_adcs.dbc"))


def test_the_guide_includes_the_example_verbatim():
    text = GUIDE.read_text()
    m = re.search(r"<!-- include: docs/examples/encode_dipole.py -->\n```python\n(.*?)```\n", text, re.S)
    assert m, "OBC_GUIDE.md has no included block of docs/examples/encode_dipole.py"
    assert m.group(1) == EXAMPLE.read_text(), "the guide's copy differs from the example file"


def test_the_cases_cover_sign_saturation_safe_mode_and_counters():
    cases = golden.DIPOLE_CASES
    assert any(m < 0 for _, m, _, _ in cases)
    assert any(abs(m) > 2147.483647 and m > 0 for _, m, _, _ in cases)
    assert any(m < -2147.483648 for _, m, _, _ in cases)
    assert any(not e for _, _, e, _ in cases)
    assert len({c for _, _, _, c in cases}) >= 6
    for t, _, _, c in cases:
        assert c == t % 16, "per-step frames carry counter = tick mod 16"


@pytest.mark.parametrize("tick,m_x,enable,counter,want", golden.dipole_vectors())
def test_example_bytes_equal_the_golden_vectors(db, tick, m_x, enable, counter, want):
    data = example.encode_dipole(db, tick, m_x, enable)
    assert f"010#{data.hex().upper()}" == want
    assert data == golden.dipole(tick, m_x, enable, counter)
    # and cantools reads back what was meant
    d = db.decode_message("DipoleCommand", data, decode_choices=False)
    assert (d["Tick"], d["Counter"], d["Enable"]) == (tick, counter, int(enable))
    assert d["Saturated"] == int(abs(m_x) > 2147.483647)


@pytest.mark.parametrize("args", [["0x1234", "7.25"], ["17", "-3.5"], ["65535", "3000"], ["9", "0", "--disable"]])
def test_the_example_run_as_a_script_prints_the_golden_frame(args):
    out = subprocess.run([sys.executable, str(EXAMPLE), *args], check=True, capture_output=True, text=True).stdout
    tick, m_x, enable = int(args[0], 0), float(args[1]), "--disable" not in args
    assert out.strip() == "010#" + golden.dipole(tick, m_x, enable, tick % 16).hex().upper()


def test_the_two_crc_implementations_agree():
    rng = random.Random(3)
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 10)))
        assert example.crc8_sae_j1850(data) == golden.crc8_j1850(data)


def test_non_finite_m_x_is_refused(db):
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError):
            example.encode_dipole(db, 1, bad)
