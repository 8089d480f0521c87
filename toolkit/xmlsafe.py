"""The one XML parser of the toolkit: no entity expansion, no DTD loading, no network.

Every place that reads XML (a URDF on the plant side, a URDF or COLLADA mesh
on the display side, a URDF whose inertials a sweep scales) parses it through
:func:`parse`, so the hardening is set once. A ``<!DOCTYPE>`` or ``<!ENTITY>``
is kept as text, never acted on; :func:`declares_dtd` tells a caller that wants
to refuse one.

Example:
    >>> from toolkit.xmlsafe import parse
    >>> parse('<robot name="r"><link name="a"/></robot>').tag
    'robot'
"""

from __future__ import annotations

from typing import Any

from lxml import etree

__all__ = ["XMLSyntaxError", "declares_dtd", "parse", "parser", "to_text"]

XMLSyntaxError = etree.XMLSyntaxError
"""What :func:`parse` raises on malformed XML (lxml's own class)."""


def parser(*, huge_tree: bool = False) -> etree.XMLParser:
    """A hardened lxml parser.

    Args:
        huge_tree: Lift libxml2's limits on text node size and tree depth, for
            large but legitimate files (COLLADA meshes); off for URDFs.

    Returns:
        An ``lxml.etree.XMLParser`` that expands no entity, loads no DTD and
        opens no network connection.
    """
    return etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, huge_tree=huge_tree
    )


def parse(data: str | bytes, *, huge_tree: bool = False) -> Any:
    """Parse XML text with :func:`parser`.

    Args:
        data: The document; text is encoded as UTF-8 first.
        huge_tree: See :func:`parser`.

    Returns:
        The root element (an ``lxml.etree._Element``).

    Raises:
        XMLSyntaxError: the text is not well-formed XML.
        ValueError: lxml refuses the input (e.g. text with an encoding
            declaration that disagrees with the bytes).
    """
    raw = data.encode("utf-8") if isinstance(data, str) else data
    return etree.fromstring(raw, parser(huge_tree=huge_tree))


def declares_dtd(root: Any, *, doctype: bool = False) -> bool:
    """True when the document of ``root`` declares a DTD.

    lxml reports any ``<!DOCTYPE>`` (bare, with a ``SYSTEM`` id or with an
    internal subset) as an internal DTD, so every declaration is seen.

    Args:
        root: An element from :func:`parse`.
        doctype: Also look at the ``<!DOCTYPE>`` line itself (a belt to the
            braces above; the replay asks for it).
    """
    info = root.getroottree().docinfo
    return info.internalDTD is not None or (doctype and bool(info.doctype))


def to_text(root: Any) -> str:
    """The element serialised as text, without an XML declaration."""
    return etree.tostring(root, encoding="unicode")
