"""What every skeleton drawing shares: the edges to draw and the colour of each side.

The benchmark is about depth flips, so the subject's left and right limbs are told apart in every
drawing (preview frames, report strips): left LEFT_RGB, right RIGHT_RGB, the trunk and head
CENTRE_RGB. A joint's side is its name's prefix (tracker.skeleton: "l_", "r_").
"""

from __future__ import annotations

from tracker.skeleton import SkeletonSpec

LEFT_RGB, RIGHT_RGB, CENTRE_RGB = (40, 150, 255), (255, 110, 20), (250, 230, 60)


def skeleton_edges(spec: SkeletonSpec) -> tuple[tuple[int, int], ...]:
    """Joint-index pairs to draw a skeleton: each body's first keypoint joins that of its nearest
    ancestor with keypoints; further keypoints of a body join its first one."""
    first: dict[str, int] = {}
    edges = []
    for i, k in enumerate(spec.keypoints):
        if k.body in first:
            edges.append((first[k.body], i))
            continue
        first[k.body] = i
        parent = spec.body(k.body).parent
        while parent is not None and parent not in first:
            parent = spec.body(parent).parent
        if parent is not None:
            edges.append((first[parent], i))
    return tuple(edges)


def side(joint: str) -> str:
    """'left', 'right' or 'centre' for a joint name."""
    return "left" if joint.startswith("l_") else "right" if joint.startswith("r_") else "centre"


def edge_rgb(joint_names, a: int, b: int) -> tuple[int, int, int]:
    """The colour of edge (a, b): its child joint's side (the shoulder-to-spine edge is the arm's)."""
    return {"left": LEFT_RGB, "right": RIGHT_RGB, "centre": CENTRE_RGB}[side(joint_names[b])]
