"""Model mismatch on the plant side: a URDF with its inertials scaled."""

from __future__ import annotations

__all__ = ["scale_urdf_masses"]

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def scale_urdf_masses(urdf_text: str, scale: float) -> str:
    """Multiply every link's mass and rotational inertia by ``scale``.

    The centres of mass are unchanged, so this is a uniform change of density;
    physical consistency (positive mass, triangle inequalities) is preserved.

    Args:
        urdf_text: URDF XML.
        scale: Factor, > 0.

    Returns:
        The scaled URDF XML.
    """
    from toolkit import xmlsafe

    root = xmlsafe.parse(urdf_text)
    for inertial in root.findall("link/inertial"):
        mass = inertial.find("mass")
        if mass is not None and mass.get("value") is not None:
            mass.set("value", repr(float(mass.get("value")) * scale))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for k in _INERTIA_KEYS:
                if inertia.get(k) is not None:
                    inertia.set(k, repr(float(inertia.get(k)) * scale))
    return xmlsafe.to_text(root)
