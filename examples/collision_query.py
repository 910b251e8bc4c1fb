"""How often coal's yes-or-no collision query calls two overlapping shapes apart.

    python examples/collision_query.py --poses 20000

Pairs of the Nextage's collision shapes (its boxes and cylinders) at random relative
turns, each moved along a random direction until coal's signed distance is a target drawn
in [-5, 5] mm; then `coal.collide` asked as the scene once asked it (no contact computed,
`enable_contact = False`) and as it asks now (with the penetration). Counted: poses that
overlap by more than 0.1 mm (by the signed distance, and for two boxes by an exact
separating-axis test too) that each query calls apart, and apart ones it calls touching.
On coal 3.0.3, 20,000 poses a pair (about 9,800 of them overlapping): the yes-or-no query
calls 1, 11, 5 and 6 overlaps apart, the other none, and neither calls an apart pose
touching (`Scene.collides` asks with the penetration: a grasp search of hundreds of
postures finds such poses).
"""

from __future__ import annotations

import argparse
import warnings

import coal
import numpy as np
import pinocchio as pin

SHAPES = {
    "forearm box": coal.Box(0.122, 0.0338, 0.062),
    "chest box": coal.Box(0.23, 0.18, 0.12),
    "wrist cylinder": coal.Cylinder(0.04, 0.15),
    "waist cylinder": coal.Cylinder(0.08, 0.385),
}
PAIRS = [
    ("forearm box", "chest box"),
    ("wrist cylinder", "chest box"),
    ("forearm box", "waist cylinder"),
    ("wrist cylinder", "waist cylinder"),
]
BAND = 1e-4
"""Poses closer than this (m) to touching are left out: either answer is right there."""


def request(contact: bool) -> coal.CollisionRequest:
    query = coal.CollisionRequest()
    query.enable_contact = contact
    query.num_max_contacts = 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        query.enable_cached_gjk_guess = False
    return query


def signed_distance(a, pose_a, b, pose_b) -> float:
    query = coal.DistanceRequest()
    query.enable_signed_distance = True
    result = coal.DistanceResult()
    coal.distance(a, pose_a, b, pose_b, query, result)
    return result.min_distance


def box_gap(a: coal.Box, pose_a, b: coal.Box, pose_b) -> float:
    """Exact separating-axis test: the largest gap (m) along the 15 axes, negative when the
    boxes overlap."""
    ra, rb = pose_a.getRotation(), pose_b.getRotation()
    half_a, half_b = np.asarray(a.halfSide), np.asarray(b.halfSide)
    offset = pose_b.getTranslation() - pose_a.getTranslation()
    axes = [ra[:, i] for i in range(3)] + [rb[:, i] for i in range(3)]
    axes += [np.cross(ra[:, i], rb[:, j]) for i in range(3) for j in range(3)]
    gaps = []
    for axis in axes:
        if np.linalg.norm(axis) > 1e-9:
            axis = axis / np.linalg.norm(axis)
            reach = half_a @ np.abs(ra.T @ axis) + half_b @ np.abs(rb.T @ axis)
            gaps.append(abs(offset @ axis) - reach)
    return max(gaps)


def near_contact(a, b, rng) -> tuple[coal.Transform3s, coal.Transform3s]:
    """b turned at random and moved along a random direction from a's centre until their
    signed distance is a target in [-5, 5] mm (bisection)."""
    pose_a = coal.Transform3s(pin.exp3(rng.normal(size=3) * 2.0), np.zeros(3))
    turn = pin.exp3(rng.normal(size=3) * 2.0)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    target, low, high = rng.uniform(-0.005, 0.005), 0.0, 1.0
    for _ in range(30):
        middle = (low + high) / 2
        if signed_distance(a, pose_a, b, coal.Transform3s(turn, direction * middle)) < target:
            low = middle
        else:
            high = middle
    return pose_a, coal.Transform3s(turn, direction * (low + high) / 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=20000, help="poses per pair of shapes")
    parser.add_argument("--seed", type=int, default=0)
    arguments = parser.parse_args()
    rng = np.random.default_rng(arguments.seed)
    yes_or_no, with_penetration = request(False), request(True)
    for name_a, name_b in PAIRS:
        a, b = SHAPES[name_a], SHAPES[name_b]
        overlapping = apart = 0
        missed = {"yes-or-no": 0, "with penetration": 0}
        false_alarms = dict.fromkeys(missed, 0)
        for _ in range(arguments.poses):
            pose_a, pose_b = near_contact(a, b, rng)
            distance = signed_distance(a, pose_a, b, pose_b)
            if isinstance(a, coal.Box) and isinstance(b, coal.Box):
                gap = box_gap(a, pose_a, b, pose_b)
                if (gap < 0) != (distance < 0):
                    continue  # the two references disagree: not counted
            if abs(distance) < BAND:
                continue
            overlapping += distance < 0
            apart += distance > 0
            for label, query in (("yes-or-no", yes_or_no), ("with penetration", with_penetration)):
                touching = coal.collide(a, pose_a, b, pose_b, query, coal.CollisionResult())
                missed[label] += distance < 0 and not touching
                false_alarms[label] += distance > 0 and touching
        print(
            f"{name_a} / {name_b}: {overlapping} overlapping, {apart} apart; called apart "
            f"while overlapping: yes-or-no {missed['yes-or-no']}, with penetration "
            f"{missed['with penetration']}; called touching while apart: "
            f"{false_alarms['yes-or-no']}, {false_alarms['with penetration']}"
        )


if __name__ == "__main__":
    main()
