"""`hil campaign --junit`: the XML validates against the Jenkins JUnit schema
(tests/python/data/junit-jenkins.xsd, checked with PyPI's xmlschema), and a deliberately
failing expectation shows up in it as a failure carrying its measured value.

With ACCEPTANCE_JUNIT set (scripts/test-all's campaign stage sets it to the XML of
campaigns/acceptance.toml), that file is validated too and must hold no failure or error.
"""
import os, pathlib, subprocess, tempfile
import xml.etree.ElementTree as ET

import pytest
import xmlschema

from test_mcap import HIL

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCHEMA = xmlschema.XMLSchema(str(ROOT / "tests" / "python" / "data" / "junit-jenkins.xsd"))

TINY = """
name = "tiny"
[[case]]
name = "bdot_short"
command = "run"
args = ["--controller", "bdot", "--minutes", "0.5", "--no-plots"]
expect = ["status == \\"complete\\"", "frames_rejected == 0", "detumble_all_s < 10"]
[[case]]
name = "bad_flag"
command = "run"
args = ["--no-such-flag"]
expect = ["status == \\"complete\\""]
"""


def test_a_failing_expectation_is_a_failure_with_its_measured_value():
    with tempfile.TemporaryDirectory(prefix="hil-campaign-") as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / "tiny.toml").write_text(TINY)
        xml = tmp / "tiny.xml"
        r = subprocess.run([HIL, "campaign", str(tmp / "tiny.toml"), "--out", str(tmp / "out"),
                            "--junit", str(xml)], capture_output=True, text=True)
        assert r.returncode == 2, r.stderr  # a case could not run: 2 wins over 1
        SCHEMA.validate(str(xml))
        suite = ET.parse(xml).getroot().find("testsuite")
        assert suite.get("tests") == "2" and suite.get("failures") == "1" and suite.get("errors") == "1"
        cases = {c.get("name"): c for c in suite.findall("testcase")}
        failures = cases["bdot_short"].findall("failure")
        assert len(failures) == 1, ET.tostring(cases["bdot_short"])
        msg = failures[0].get("message")
        assert "detumble_all_s < 10" in msg and "measured null" in msg, msg
        assert cases["bad_flag"].find("error") is not None
        assert "[[ATTACHMENT|" in cases["bdot_short"].find("system-out").text


def test_the_acceptance_campaign_xml_is_valid_and_green():
    path = os.environ.get("ACCEPTANCE_JUNIT")
    if not path:
        pytest.skip("ACCEPTANCE_JUNIT not set: scripts/test-all's campaign stage runs this with it")
    SCHEMA.validate(path)
    suite = ET.parse(path).getroot().find("testsuite")
    assert int(suite.get("tests")) >= 10
    bad = [c.get("name") for c in suite.findall("testcase")
           if c.find("failure") is not None or c.find("error") is not None]
    assert not bad, f"acceptance cases failed or could not run: {bad}"
