"""MJCF body models built from the shared skeleton (tracker.skeleton) for one subject.

The MJCF is generated, not hand-written, so the generator's MuJoCo model and the tracker's own
kinematics cannot drift apart: both read the same topology, joint axes, limits and anthropometry.
Flesh is one ellipsoid geom per body. Self-collision is on between non-adjacent bodies (MuJoCo
already skips parent/child pairs; the skeleton's `adjacent` pairs are excluded explicitly), so
MuJoCo contacts measure interpenetration of a pose.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from tracker.skeleton import Proportions, SkeletonSpec, body_geometry, keypoint_offsets, skeleton

_FMT = "{:.17g}"


def _vec(v) -> str:
    return " ".join(_FMT.format(float(x)) for x in v)


def build_mjcf(spec: SkeletonSpec | str, props: Proportions | None = None, *, floor: bool = True) -> str:
    """The MJCF XML string of `spec` for subject `props` (standard humanoid if None).

    Keypoints become sites named after them; each body carries one ellipsoid geom named
    '<body>_flesh'. Joints carry the skeleton's limits (root DOFs unlimited).
    """
    spec = skeleton(spec) if isinstance(spec, str) else spec
    props = props or Proportions()
    geo = body_geometry(spec, props)
    kp = keypoint_offsets(spec, props)

    root = ET.Element("mujoco", model=spec.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep="0.002", gravity="0 0 -9.81")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", damping="2", armature="0.02")
    ET.SubElement(default, "geom", contype="1", conaffinity="1", condim="3", density="1000", margin="0")
    world = ET.SubElement(root, "worldbody")
    if floor:
        ET.SubElement(world, "geom", name="floor", type="plane", size="20 20 0.1", contype="2", conaffinity="1")

    elems: dict[str | None, ET.Element] = {None: world}
    for b in spec.bodies:
        g = geo[b.name]
        el = ET.SubElement(elems[b.parent], "body", name=b.name, pos=_vec(g.pos))
        elems[b.name] = el
        for j in b.joints:
            attrs = dict(name=j.name, type=j.kind, axis=_vec(j.axis), pos="0 0 0")
            if j.range is not None:
                attrs.update(range=_vec(j.range), limited="true")
            ET.SubElement(el, "joint", **attrs)
        ET.SubElement(el, "geom", name=f"{b.name}_flesh", type="ellipsoid",
                      pos=_vec(g.flesh_center), size=_vec(g.flesh_semi_axes))
    for k, off in zip(spec.keypoints, kp):
        ET.SubElement(elems[k.body], "site", name=k.name, pos=_vec(off), size="0.01")

    contact = ET.SubElement(root, "contact")
    for a, b in spec.adjacent:
        ET.SubElement(contact, "exclude", body1=a, body2=b)
    return ET.tostring(root, encoding="unicode")


def load_model(spec: SkeletonSpec | str, props: Proportions | None = None, *, floor: bool = True) -> mujoco.MjModel:
    """A compiled MuJoCo model of `spec` for subject `props`."""
    return mujoco.MjModel.from_xml_string(build_mjcf(spec, props, floor=floor))


def keypoints_world(model: mujoco.MjModel, data: mujoco.MjData, names) -> np.ndarray:
    """(J, 3) world positions of the keypoint sites `names` after mj_kinematics/mj_forward."""
    return np.array([data.site(n).xpos for n in names])
