"""The ICD's schema listing is the one the code embeds in recordings."""

from __future__ import annotations

from pathlib import Path

from streamest.telemetry.schema import proto_text

ROOT = Path(__file__).resolve().parents[1]


def test_icd_schema_matches_code():
    text = (ROOT / "docs" / "ICD.md").read_text()
    block = text.split("<!-- proto:begin -->")[1].split("<!-- proto:end -->")[0]
    listed = block.strip().removeprefix("```proto").removesuffix("```").strip()
    assert listed == proto_text().strip(), "docs/ICD.md is stale: regenerate it from proto_text()"


def test_readme_gives_the_ci_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m pytest" in readme and "python -m pytest" in ci
    assert "streamest demo" in readme


def test_icd_lists_the_mavlink_dialect():
    """Every message of mss.xml appears in the ICD's table with its ID."""
    import xml.etree.ElementTree as ET

    text = (ROOT / "docs" / "ICD.md").read_text()
    table = text.split("<!-- mavlink:begin -->")[1].split("<!-- mavlink:end -->")[0]
    xml = ET.parse(ROOT / "streamest" / "telemetry" / "mavlink" / "mss.xml")
    msgs = xml.getroot().find("messages")
    for m in msgs:
        assert f"| {m.get('id')} | `{m.get('name')}` |" in table, m.get("name")
        for f in m.findall("field"):
            assert f"`{f.get('name')}`" in table, (m.get("name"), f.get("name"))
