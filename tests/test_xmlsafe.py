"""The one XML parser: entities stay unexpanded, no DTD or file is read, one place parses."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from toolkit import xmlsafe

ROOT = Path(__file__).resolve().parents[1]


def test_an_internal_entity_is_not_expanded():
    root = xmlsafe.parse('<!DOCTYPE r [<!ENTITY e "expanded">]><r>&e;</r>')
    assert "expanded" not in xmlsafe.to_text(root)
    assert root.text is None  # the reference stays a reference


def test_an_external_entity_file_is_never_read(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-42")
    doc = f'<!DOCTYPE r [<!ENTITY x SYSTEM "file://{secret}">]><r>&x;</r>'
    root = xmlsafe.parse(doc)
    assert "TOP-SECRET-42" not in xmlsafe.to_text(root)
    assert "TOP-SECRET-42" not in "".join(root.itertext())


def test_an_external_dtd_is_not_loaded(tmp_path):
    dtd = tmp_path / "evil.dtd"
    dtd.write_text('<!ENTITY leak "FROM-THE-DTD">')
    root = xmlsafe.parse(f'<!DOCTYPE r SYSTEM "file://{dtd}"><r>&leak;</r>')
    assert "FROM-THE-DTD" not in xmlsafe.to_text(root)


@pytest.mark.parametrize(
    ("doc", "declared"),
    [
        ("<robot/>", False),
        ("<!DOCTYPE robot><robot/>", True),
        ('<!DOCTYPE robot SYSTEM "robot.dtd"><robot/>', True),
        ('<!DOCTYPE robot [<!ENTITY a "b">]><robot/>', True),
    ],
)
def test_declares_dtd_sees_every_doctype(doc, declared):
    root = xmlsafe.parse(doc)
    assert xmlsafe.declares_dtd(root) is declared
    assert xmlsafe.declares_dtd(root, doctype=True) is declared


def test_text_and_bytes_parse_alike():
    text = '<robot name="r"><link name="ä"/></robot>'
    assert xmlsafe.to_text(xmlsafe.parse(text)) == xmlsafe.to_text(
        xmlsafe.parse(text.encode("utf-8"))
    )


def test_malformed_xml_raises_the_syntax_error_with_its_position():
    with pytest.raises(xmlsafe.XMLSyntaxError) as info:
        xmlsafe.parse("<robot>\n<link></robot>")
    assert info.value.position[0] == 2


def test_huge_tree_lifts_the_depth_limit_only_when_asked():
    deep = "<a>" * 300 + "</a>" * 300  # libxml2 refuses more than 256 levels by default
    with pytest.raises(xmlsafe.XMLSyntaxError):
        xmlsafe.parse(deep)
    assert xmlsafe.parse(deep, huge_tree=True).tag == "a"


def test_the_parser_is_hardened():
    p = xmlsafe.parser()
    # lxml exposes no getters; a parse of an entity-bearing document shows the settings
    from lxml import etree

    root = etree.fromstring(b'<!DOCTYPE r [<!ENTITY e "v">]><r>&e;</r>', p)
    assert root.text is None


def test_no_other_module_builds_its_own_xml_parser():
    """Every XML parse of the toolkit goes through toolkit/xmlsafe.py."""
    pattern = re.compile(r"XMLParser\(|etree\.fromstring\(|etree\.parse\(|xml\.etree|minidom")
    offenders = [
        str(p.relative_to(ROOT))
        for p in (ROOT / "toolkit").rglob("*.py")
        if p.name != "xmlsafe.py" and pattern.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []
