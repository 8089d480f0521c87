"""Shared by the replay tests: small team records and a static meshcat scene."""

from __future__ import annotations

import numpy as np

from toolkit.records.record import Record
from toolkit.viz import replay
from toolkit.viz.meshes import import_meshcat
from toolkit.viz.replay import build_scene

COLOURS = [
    (0.86, 0.24, 0.18, 1.0),
    (0.18, 0.52, 0.86, 1.0),
    (0.20, 0.70, 0.30, 1.0),
    (0.92, 0.65, 0.10, 1.0),
]


def two_link_urdf(name: str, rgba: tuple[float, ...] | None, cylinder: bool = False) -> str:
    """A planar 2-link arm (joints about -y) with box/cylinder/sphere visuals."""
    mat = (
        f'<material name="{name}_c"><color rgba="{" ".join(map(str, rgba))}"/></material>'
        if rgba is not None
        else ""
    )
    body = '<cylinder length="{l}" radius="0.03"/>' if cylinder else '<box size="{l} 0.05 0.05"/>'
    rpy = "0 1.5707963267948966 0" if cylinder else "0 0 0"

    def link(k: int, length: float) -> str:
        return (
            f'<link name="link_{k}"><inertial><origin xyz="{length / 2} 0 0"/><mass value="1"/>'
            '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/></inertial>'
            f'<visual><origin xyz="{length / 2} 0 0" rpy="{rpy}"/><geometry>'
            + body.format(l=length)
            + f"</geometry>{mat}</visual>"
            '<visual><geometry><sphere radius="0.04"/></geometry>'
            '<material name="grey"><color rgba="0.5 0.5 0.5 1"/></material></visual></link>'
        )

    joint = (
        '<joint name="joint_{k}" type="revolute"><parent link="{p}"/><child link="link_{k}"/>'
        '<origin xyz="{x} 0 0"/><axis xyz="0 -1 0"/>'
        '<limit lower="-3.14" upper="3.14" effort="50" velocity="10"/></joint>'
    )
    return (
        f'<?xml version="1.0"?><robot name="{name}"><link name="base_link"><visual>'
        '<origin xyz="0 0 -0.05"/><geometry><box size="0.1 0.1 0.1"/></geometry>'
        '<material name="grey"><color rgba="0.5 0.5 0.5 1"/></material></visual></link>'
        + link(1, 1.0)
        + link(2, 0.96)
        + joint.format(k=1, p="base_link", x=0.0)
        + joint.format(k=2, p="link_1", x=1.0)
        + "</robot>"
    )


def paper_urdfs() -> list[str]:
    """The four paper followers (toolkit.urdf_gen), or look-alikes if it is missing."""
    try:
        from toolkit.urdf_gen import TABLE2, arm_urdf_text
    except ImportError:
        return [two_link_urdf(f"follower_{k + 1}", c) for k, c in enumerate(COLOURS)]
    return [arm_urdf_text(p) for p in TABLE2]


def team_record(
    horizon: float = 4.0,
    rate: float = 1000.0,
    urdfs: list[str] | None = None,
    robots: list[dict] | None = None,
) -> Record:
    """Four 2-link followers on a line along +y, 0.5 m apart, swinging with phase lags."""
    urdfs = urdfs or paper_urdfs()
    n = len(urdfs)
    t = np.arange(0.0, horizon + 0.5 / rate, 1.0 / rate)
    q = np.zeros((t.size, 2 * n))
    q_leader = np.zeros_like(q)
    for i in range(n):
        for sig, lag in ((q, 0.0), (q_leader, 0.4)):
            phase = 2 * np.pi * 0.25 * t + 0.7 * i + lag
            sig[:, 2 * i] = 0.6 + 0.7 * np.sin(phase)
            sig[:, 2 * i + 1] = 0.9 * np.cos(phase)
    bases = []
    for k in range(n):
        B = np.eye(4)
        B[1, 3] = 0.5 * k
        bases.append(B.tolist())
    names = [f"follower_{k + 1}" for k in range(n)]
    meta = {
        "followers": names,
        "joint_offsets": list(range(0, 2 * n + 1, 2)),
        "urdf": urdfs,
        "robots": robots
        or [{"name": m, "source": "<text>", "urdf_dir": None, "package_dirs": []} for m in names],
        "base_placements": bases,
        "edges": [["leader", names[0], 0.0]]
        + [[names[k], names[k + 1], 0.1] for k in range(n - 1)]
        + [[names[-1], names[0], 0.1]],
        "law": "blf",
    }
    return Record({"t": t, "q": q, "q_leader": q_leader}, meta)


def static_scene(record: Record, **kwargs):
    window = replay.StaticWindow()
    vis = import_meshcat().Visualizer(window=window)
    return window, vis, build_scene(vis, record, **kwargs)


STL = (
    b"solid m\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.2 0 0\nvertex 0 0.2 0\n"
    b"endloop\nendfacet\nendsolid m\n"
)


def mesh_urdf(filename: str) -> str:
    return two_link_urdf("m", COLOURS[1]).replace(
        '<sphere radius="0.04"/>', f'<mesh filename="{filename}" scale="1 1 1"/>', 1
    )
