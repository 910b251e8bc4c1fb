"""Dual-hand grasp IK: a configuration with both hands on the cube's hooks.

Damped least squares on the stacked 6D errors of the two hands (`pin.log6` of each hand's
placement relative to its hook, in the hand's frame), with a postural bias toward the
scene's rest posture in the null space of the hands' Jacobian, so that the redundant
joints (the Nextage's chest and head, a 7-DOF arm's elbow) stay natural. Joint limits are
kept by clamping every step. The result is reported as a grasp only after `verify_grasp`,
an independent check.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import eigenpy
import numpy as np
import pinocchio as pin

from workbench.options import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, check_ranges
from workbench.scenario import Placement
from workbench.scene import Scene, format_pairs

REASONS = ("ok", "unreachable", "joint_limits", "collision", "not_converged")

REDUNDANT_TURNS = (0.3, -0.3, 0.6, -0.6, 0.9, -0.9)
"""Turns (rad) of the profile's redundant joints (`Scene.redundant_direction`: the Nextage's
chest) that the first restarts try, from the first attempt's solution."""
_SAME_SELF_MOTION = 0.1
"""A colliding attempt within this (rad, every joint) of a configuration that a followed
self-motion passed through lies on that self-motion: `solve_grasp` does not follow it again."""
_STALL_PROGRESS = 0.01
"""A solve has stalled when its error fell by less than this share over the last
`GraspOptions.stall_window` iterations (then a restart does better than more steps)."""
SELF_MOTION_STEP = 0.03
"""Step (rad, along the unit null-space direction) of `self_motion_grasps`."""
SELF_MOTION_STEPS = 60
"""Steps of `self_motion_grasps` each way: about a radian of the Nextage's chest."""
SELF_MOTION_SPACING = 0.12
"""Spacing (rad along the self-motion) of the grasps that the task takes from each free
stretch of a grasp's self-motion (`self_motion_grasps`): about 0.1 rad of the Nextage's
chest, where one grasp of a stretch has no free pre-grasp and its neighbour has."""


@dataclass(frozen=True)
class GraspTolerances:
    """What counts as a hand on its hook."""

    position: float = 1e-3
    """Largest distance (m) between a hand frame and its hook."""
    rotation: float = 1e-2
    """Largest angle (rad) between a hand frame and its hook."""


@dataclass(frozen=True)
class GraspOptions:
    """Tuning of the IK iterations; the defaults suit both cold and warm starts."""

    max_iterations: int = 100
    """Newton steps of one attempt."""
    damping: float = 1e-6
    """Levenberg-Marquardt damping added to J J^T; keeps steps bounded near singularities."""
    max_step: float = 0.4
    """Largest joint step (rad, infinity norm) per iteration: keeps cold starts stable."""
    posture_gain: float = 0.05
    """Fraction of the distance to the rest posture taken per iteration, in the null space.
    Larger values make warm starts wander (and take more iterations) for little gain."""
    convergence: float = 5e-4
    """Stop when the stacked 6D error norm is below this (m and rad: at most 0.5 mm and
    0.5 mrad per hand, half the tolerances). A warm start 1 cm away gets there in one
    Newton step (measured: 2-3.5e-4 after it), a cold start lands far below it."""
    stall_window: int = 8
    """Give up when the error has not dropped by 1% over this many iterations."""
    restarts: int = 20
    """Further attempts when the first lands in a collision, at a limit or stalls: first
    with the redundant joints turned (REDUNDANT_TURNS), then from random postures around the rest
    posture. On the 400 placements of assets/cases/random.toml, 4 random restarts grasp
    85% of those that 60 restarts can reach, 16 grasp 97%, these 20 grasp 98%. The planner
    sets 0: it wants the grasp nearest its warm start, not any grasp."""
    restart_spread: float = 1.0
    """Standard deviation (rad) of the random postures of the restarts (0.6 finds 93% of
    the reachable placements with 8 restarts, 1.0 finds 97%, 1.5 fewer again)."""
    arm_restarts: int = 300
    """Further attempts once every restart has failed: every other one keeps one of the
    attempts that failed only by a collision (the hands on their hooks, within the limits)
    and draws one arm's joints again, uniformly within their limits; the others draw every
    joint that moves a hand so (`_starts`). When no attempt collided, from those stalled
    at a joint limit. Off without restarts (a warm start asks for the grasp nearest it, not
    any grasp); an attempt budget, not a time budget, so that a seed gives the same grasp
    on any machine. A hook beyond the arm's reach is refused before any attempt
    (`Scene.out_of_reach`). With 300 rather than 200, anywhere.toml (2 seeds) and a fresh
    400 placements (`cases random --seed 91`) verify every placement that 1000 plain
    restarts do (200 missed one of each), for 0.05-0.15 s more on each refusal
    (docs/measurements.md)."""
    self_motions: int = 8
    """Then the self-motion (`self_motion_grasps`) of up to this many colliding attempts is
    followed out of the collision, each on a self-motion not followed yet (a few ms to a
    few tens each). On the 800 placements of assets/cases/random.toml (seeds 0 and 1)
    these and the whole draws of `arm_restarts` verify 397, every one of the 395 that 1000
    plain restarts verify among them (docs/measurements.md)."""
    check_collisions: bool = True
    explain: bool = True
    """Name the colliding pairs (a full pass over every pair: ~1 ms). Off in hot loops."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            max_iterations=AT_LEAST_ONE,
            damping=NON_NEGATIVE,
            max_step=POSITIVE,
            posture_gain=FRACTION,
            convergence=POSITIVE,
            stall_window=AT_LEAST_ONE,
            restarts=NON_NEGATIVE,
            restart_spread=NON_NEGATIVE,
            arm_restarts=NON_NEGATIVE,
            self_motions=NON_NEGATIVE,
        )


@dataclass(frozen=True)
class HandErrors:
    """Distance (m) and angle (rad) from each hand frame to its hook."""

    left_position: float
    left_rotation: float
    right_position: float
    right_rotation: float

    @property
    def worst_position(self) -> float:
        return max(self.left_position, self.right_position)

    @property
    def worst_rotation(self) -> float:
        return max(self.left_rotation, self.right_rotation)


@dataclass(frozen=True)
class GraspVerdict:
    """The independent check of a grasp configuration."""

    ok: bool
    reason: str
    message: str
    hand_errors: HandErrors
    collision_pairs: tuple[tuple[str, str], ...] = ()
    limit_violations: tuple[str, ...] = ()


@dataclass(frozen=True)
class GraspResult:
    """The outcome of `solve_grasp`. `ok` only when `verify_grasp` accepted `q`."""

    q: np.ndarray = field(repr=False)
    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    hand_errors: HandErrors
    iterations: int
    seconds: float
    collision_pairs: tuple[tuple[str, str], ...] = ()

    def figures(self) -> dict:
        """The solve's time and iterations, and how far each hand ended from its hook."""
        return {
            "seconds": self.seconds,
            "iterations": self.iterations,
            "hand_errors": dataclasses.asdict(self.hand_errors),
        }


def solve_grasp(
    scene: Scene,
    cube: pin.SE3 | Placement,
    q_init: np.ndarray | None = None,
    options: GraspOptions = GraspOptions(),
    tolerances: GraspTolerances = GraspTolerances(),
    rng: np.random.Generator | None = None,
) -> GraspResult:
    """Find q with both hands on the hooks of the cube at `cube`, starting from `q_init`
    (default: the rest posture). Warm starts from a nearby grasp take two or three
    iterations. When an attempt fails, up to `options.restarts` more start from the
    redundant joints turned and from random postures drawn from `rng` (default: seeded by
    nothing but the call, so reproducible); when all of them fail and some only by a
    collision, those are restarted arm by arm (`_starts`) and their self-motion is followed
    out of the collision (`GraspOptions.arm_restarts`, `self_motions`). Deterministic for a
    given rng: a budget of attempts, not of seconds. The result reports the first verified
    grasp, else the first attempt's failure (with a collision, the pairs and how many
    postures were tried). A hook out of reach (`Scene.out_of_reach`) is refused before any
    attempt from the rest posture, and from a warm start once its first attempt has missed
    the hooks."""
    started = time.perf_counter()
    cube = cube.se3() if isinstance(cube, Placement) else cube
    first = scene.q_rest if q_init is None else np.asarray(q_init, dtype=float)
    failed = []  # (q, verdict, reason, message) of each attempt, in turn
    total_iterations = 0

    def unreachable() -> GraspResult | None:
        too_far = scene.out_of_reach(cube, tolerances.position, tolerances.rotation)
        if too_far is None:
            return None
        q = first.copy()
        return GraspResult(
            q,
            False,
            "unreachable",
            too_far,
            hand_errors(scene, q, cube),
            total_iterations,
            time.perf_counter() - started,
        )

    # A cold start asks the reach bound first; a warm start (the carry's thousands of
    # steps) nearly always converges at once, so it asks only once its attempt has failed.
    if q_init is None and (refused := unreachable()) is not None:
        return refused
    hooks = scene.hook_placements(cube)
    for start in _starts(scene, first, failed, options, rng):
        q, iterations, error_norm, stalled = _iterate(scene, hooks, start, options)
        total_iterations += iterations
        verdict = verify_grasp(
            scene,
            q,
            cube,
            tolerances,
            check_collisions=options.check_collisions,
            explain=options.explain and not failed,
        )
        reason, message = verdict.reason, verdict.message
        if not verdict.ok and reason == "off_hooks":
            reason, message = _why_not_converged(scene, q, error_norm, stalled, iterations)
        if verdict.ok:
            return _grasp_result(q, verdict, reason, message, total_iterations, started)
        failed.append((q, verdict, reason, message))
        # Hands on their hooks (a collision) is a placement within reach: no bound to ask.
        first_miss = q_init is not None and len(failed) == 1 and reason != "collision"
        if first_miss and (refused := unreachable()) is not None:
            return refused
    followed = np.empty((0, scene.model.nv))  # where the self-motions followed passed
    budget = options.self_motions if options.restarts else 0
    for q_colliding in (attempt[0] for attempt in failed if attempt[2] == "collision"):
        if budget == 0:
            break
        if len(followed) and np.abs(followed - q_colliding).max(axis=1).min() < _SAME_SELF_MOTION:
            continue  # on a self-motion already followed
        budget -= 1
        passed = []
        other = next(self_motion_grasps(scene, cube, q_colliding, visited=passed), None)
        followed = np.concatenate([followed, np.reshape(passed, (-1, scene.model.nv))])
        if other is not None:
            verdict = verify_grasp(scene, other, cube, tolerances)
            if verdict.ok:
                return _grasp_result(
                    other, verdict, "ok", verdict.message, total_iterations, started
                )
    q, verdict, reason, message = failed[0]
    if reason == "collision" and options.explain and options.restarts:
        message = f"{message} (no free grasp from {len(failed)} postures)"
    return _grasp_result(q, verdict, reason, message, total_iterations, started)


def solve_grasp_step(
    scene: Scene,
    cube: pin.SE3,
    q_init: np.ndarray,
    options: GraspOptions,
    tolerances: GraspTolerances = GraspTolerances(),
) -> tuple[np.ndarray, str]:
    """`solve_grasp`'s q and reason word (no message, no restarts) for the planner's
    thousands of small warm-started steps, each verified again with its path
    (`verify_path`). Where the iterations converged, the hands are on their hooks within
    `tolerances` (`converged_is_on_hooks`) and q is within the limits (the iterations clamp
    it), so only the collision is checked; else `verify_grasp` decides. "ok" and
    "collision" where `solve_grasp` with no restarts says so, with the same q, in two
    thirds of its time."""
    q, _, error_norm, _ = _iterate(scene, scene.hook_placements(cube), q_init, options)
    if error_norm < options.convergence and converged_is_on_hooks(options, tolerances):
        collides = options.check_collisions and scene.collides(q, cube)
        return q, "collision" if collides else "ok"
    verdict = verify_grasp(
        scene, q, cube, tolerances, check_collisions=options.check_collisions, explain=False
    )
    return q, verdict.reason


def converged_is_on_hooks(options: GraspOptions, tolerances: GraspTolerances) -> bool:
    """Whether IK iterations that converged (the stacked log6 error of the hands below
    `options.convergence`) leave both hands within `tolerances` of their hooks: a hand's
    angle to its hook is its error's angular part, and its distance is the linear part
    times SO(3)'s left Jacobian, whose norm is at most 1 + 2/3 of the angle."""
    bound = options.convergence
    return bound <= tolerances.rotation and bound * (1.0 + 2.0 * bound / 3.0) <= tolerances.position


def _starts(scene: Scene, start, failed, options: GraspOptions, rng):
    """The IK's starting postures, lazily (`failed` fills as they are tried): `start`;
    the redundant joints (the Nextage's chest) turned from its solution, which is what most
    often clears a collision; random postures around the rest posture (of the joints that
    move a hand; the others stay at `start`); then, when all of those failed,
    `arm_restarts` more: every other one keeps one of those that failed only by a collision
    (else one stalled at a joint limit) and draws one arm again within its limits (the
    left, the right, both in turn), the redundant joints nudged: the two arms are nearly
    independent, and the colliding arm's family (elbow, wrist) is what has to change, which
    draws around the rest posture seldom reach (near the wall, the right elbow comes down
    onto it); the others draw every joint that moves a hand within its limits, which
    reaches the families far from the rest posture (random.toml's random-079 goal is held
    only with the chest turned 1.16 rad and the left wrist on its limit)."""
    model = scene.model
    yield start
    if not options.restarts:
        return
    rng = rng if rng is not None else np.random.default_rng(0)  # not per warm start
    # Only the joints that move a hand are drawn: the IK never moves the others (a head),
    # and a grasp with the head turned at random is one the carry cannot join to the
    # other end's grasp, which keeps it still.
    moving = scene.moves_a_hand
    for attempt in range(options.restarts):
        if attempt < len(REDUNDANT_TURNS):
            yield failed[0][0] + REDUNDANT_TURNS[attempt] * scene.redundant_direction
        else:
            drawn = rng.normal(0.0, options.restart_spread, model.nv)
            yield np.where(moving, scene.q_rest + drawn, start)
    # From those stalled at a joint limit when none collided, as many: at random.toml's
    # random-097 goal (seed 1) every attempt stalls at one, and a quarter as many draws
    # (1,643 iterations) stop short of the grasp that these find (after 4,510).
    kind = "collision" if any(a[2] == "collision" for a in failed) else "joint_limits"
    bases, seen = [], 0  # the attempts of that kind, those of this phase included
    arms = arm_indices(scene)
    low, high = scene.sampling_bounds
    for attempt in range(options.arm_restarts):
        bases += [a[0] for a in failed[seen:] if a[2] == kind]
        seen = len(failed)
        if not bases:
            return
        if attempt % 2:
            yield np.where(moving, rng.uniform(low, high), start)
            continue
        q = bases[attempt % len(bases)].copy()
        for index in arms[attempt % 3 : attempt % 3 + 1] if attempt % 3 < 2 else arms:
            q[index] = rng.uniform(low[index], high[index])
        nudge = rng.normal(0.0, 0.3 * options.restart_spread) * scene.redundant_direction
        yield q + nudge


def arm_indices(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The q indices (one per degree of freedom) of the joints that move only the left
    hand, and only the right (the joints between the root and both hands, a chest, out)."""
    left, right = scene.hand_dofs
    return np.array(sorted(left - right)), np.array(sorted(right - left))


def _grasp_result(q, verdict: GraspVerdict, reason, message, iterations, started) -> GraspResult:
    return GraspResult(
        q=q,
        ok=verdict.ok,
        reason=reason,
        message=message,
        hand_errors=verdict.hand_errors,
        iterations=iterations,
        seconds=time.perf_counter() - started,
        collision_pairs=verdict.collision_pairs,
    )


@dataclass(frozen=True)
class HandsResult:
    """The outcome of `solve_hands`."""

    q: np.ndarray = field(repr=False)
    """The last iterate (within the limits), whether or not it converged."""
    ok: bool
    reason: str
    """"ok", "joint_limits" (stalled with joints at their limits) or "not_converged"."""
    message: str


def solve_hands(
    scene: Scene,
    targets: tuple[pin.SE3, pin.SE3],
    q_init: np.ndarray,
    options: GraspOptions = GraspOptions(posture_gain=0.0),
) -> HandsResult:
    """q with the left and right hand frames at `targets`, by the grasp's iterations from
    q_init (default options: no postural bias, so q stays near q_init). Limits are kept;
    collisions are the caller's to check. The task planner moves the hands on and off the
    cube with it."""
    q, iterations, error_norm, stalled = _iterate(scene, targets, q_init, options)
    if error_norm < options.convergence:
        return HandsResult(q, True, "ok", "the hands are on their targets")
    reason, message = _why_not_converged(scene, q, error_norm, stalled, iterations)
    return HandsResult(
        q, False, "joint_limits" if reason == "joint_limits" else "not_converged", message
    )


_SELF_MOTION_IK = GraspOptions(restarts=0, posture_gain=0.0, explain=False, max_iterations=10)
"""A step of the self-motion converges in two or three iterations; one that takes more than
ten is sliding along a joint limit, and there the self-motion ends (at a hundred, the
refusal of r77-005's goal of `cases random --seed 77` spent 1.5 s of its 1.7 in such
steps; at ten, 0.3 s in all, and random.toml's grasps are the same)."""


def self_motion_grasps(
    scene: Scene,
    cube: pin.SE3 | Placement,
    q: np.ndarray,
    step: float = SELF_MOTION_STEP,
    steps: int = SELF_MOTION_STEPS,
    spacing: float | None = None,
    visited: list[np.ndarray] | None = None,
) -> Iterator[np.ndarray]:
    """Other grasps of the cube at `cube` on q's self-motion: the hands stay on their hooks
    while the redundant joints turn (the null space of the hands' Jacobian, the still joints
    left out, followed both ways from the grasp q and put back on the hooks by the IK every
    step; held at a joint limit, it slides along it). The self-motion can leave the free
    space and come back into it: returned is the first verified grasp of each
    collision-free stretch after a colliding one, q's own stretch left out, and with
    `spacing`, one every `spacing` (rad along the self-motion) further along each stretch,
    q's own included (when q itself collides, its stretch is a colliding one: the first free
    stretch either way is another). Lazily; each configuration it passes through is appended
    to `visited` when given. The stretches between collide, so these are other grasps to
    try, not motions from q. Near the chest a grasp's own stretch can be a narrow one from which the
    cube cannot rise, while another stretch lifts it, and only part of that one can open
    the hands.

    Where the null space has several dimensions (Baxter's two 7-DOF arms: 2, Talos's 4),
    each direction of its basis at q is followed both ways: the first (the least singular
    direction of the hands' Jacobian) as it turns from step to step, each other one
    continued by projecting the last step's direction onto the null space there. The first
    direction's grasps come first."""
    cube = cube.se3() if isinstance(cube, Placement) else cube
    model, data = scene.model, scene.data().model
    moving = np.ones(model.nv, dtype=bool)
    moving[scene.still_indices] = False
    jacobian = np.empty((12, model.nv))
    pin.computeJointJacobians(model, data, scene.pin_q(np.asarray(q, dtype=float)))
    _hands_jacobian(scene, data, jacobian)
    dimensions = len(_null_space(jacobian[:, moving]))
    own_free = verify_grasp(scene, q, cube, explain=False).ok
    for basis, sign in ((b, s) for b in range(max(1, dimensions)) for s in (1.0, -1.0)):
        current, previous, in_free = np.asarray(q, dtype=float), None, own_free
        along = 0.0  # since q or the last grasp returned
        for _ in range(steps):
            pin.computeJointJacobians(model, data, scene.pin_q(current))
            _hands_jacobian(scene, data, jacobian)
            direction = np.zeros(model.nv)
            if basis == 0:
                direction[moving] = np.linalg.svd(jacobian[:, moving])[2][-1]
            else:
                null = _null_space(jacobian[:, moving])
                if len(null) <= (basis if previous is None else 1):
                    break  # the null space lost this dimension here
                direction[moving] = (
                    null[-1 - basis] if previous is None else null.T @ (null @ previous[moving])
                )
                norm = np.linalg.norm(direction)
                if norm < 1e-6:
                    break
                direction /= norm
            if previous is None:
                direction *= sign if direction[np.argmax(np.abs(direction))] > 0 else -sign
            elif direction @ previous < 0:
                direction = -direction
            result = solve_grasp(scene, cube, current + step * direction, _SELF_MOTION_IK)
            if result.reason not in ("ok", "collision") or (
                np.abs(result.q - current).max() > 4 * step
            ):
                break  # off the hooks, or the IK jumped: the self-motion ends here
            along += step
            if result.ok and (not in_free or (spacing is not None and along >= spacing - 1e-9)):
                yield result.q
                along = 0.0
            current, previous, in_free = result.q, direction, result.ok
            if visited is not None:
                visited.append(current)


def _null_space(jacobian: np.ndarray) -> np.ndarray:
    """An orthonormal basis (rows) of the null space of `jacobian`, the least singular
    direction last."""
    _, singular, vt = np.linalg.svd(jacobian)
    rank = int(np.count_nonzero(singular > 1e-6 * max(singular[0], 1e-12)))
    return vt[rank:]


def _iterate(scene: Scene, targets, q_init, options: GraspOptions):
    """The damped least-squares iterations toward the hands' (left, right) targets;
    returns (q, iterations, last error norm, stalled)."""
    model = scene.model
    data = scene.data().model
    lower, upper, q_rest = scene.lower, scene.upper, scene.q_rest
    hook_left, hook_right = targets
    left, right = scene.left_hand_id, scene.right_hand_id
    q = np.asarray(q_rest if q_init is None else q_init, dtype=float)
    q = np.minimum(np.maximum(q, lower), upper)
    jacobian = np.empty((12, model.nv))
    error = np.empty(12)
    diagonal = np.arange(12) * 13  # flat indices of a 12x12 diagonal
    convergence_squared = options.convergence**2
    history = []
    error_norm = np.inf
    for iteration in range(options.max_iterations + 1):
        pin.computeJointJacobians(model, data, scene.pin_q(q))
        error[:6] = pin.log6(pin.updateFramePlacement(model, data, left).actInv(hook_left)).vector
        error[6:] = pin.log6(pin.updateFramePlacement(model, data, right).actInv(hook_right)).vector
        error_squared = error @ error
        if error_squared < convergence_squared or iteration == options.max_iterations:
            return q, iteration, math.sqrt(error_squared), False
        error_norm = math.sqrt(error_squared)
        history.append(error_norm)
        if (
            len(history) > options.stall_window
            and error_norm > (1.0 - _STALL_PROGRESS) * history[-options.stall_window - 1]
        ):
            return q, iteration, error_norm, True
        _hands_jacobian(scene, data, jacobian)
        # Damped least squares with a postural prior p: minimise |J dq - e|^2 + d |dq - p|^2,
        # i.e. dq = p + J^T (J J^T + d I)^-1 (e - J p), the posture step projected into the
        # null space of the hands' Jacobian (as d -> 0), at the cost of one 12x12 solve.
        posture = options.posture_gain * (q_rest - q)
        normal = jacobian @ jacobian.T
        normal.flat[diagonal] += options.damping
        # eigenpy's Cholesky: 4.5 us against numpy.linalg.solve's 14 us for this 12x12.
        step = posture + jacobian.T @ eigenpy.LLT(normal).solve(error - jacobian @ posture)
        largest = np.abs(step).max()
        if largest > options.max_step:
            step *= options.max_step / largest
        q = np.minimum(np.maximum(q + step, lower), upper)
    return q, options.max_iterations, error_norm, False  # pragma: no cover (loop returns)


def _hands_jacobian(scene: Scene, data: pin.Data, out: np.ndarray) -> None:
    """Both hands' frame Jacobians (local frames, left above right) into `out` (12 x nv),
    from `data`'s joint Jacobians (`pin.computeJointJacobians` at the q in question)."""
    out[:6] = pin.getFrameJacobian(scene.model, data, scene.left_hand_id, pin.LOCAL)
    out[6:] = pin.getFrameJacobian(scene.model, data, scene.right_hand_id, pin.LOCAL)


def _why_not_converged(scene: Scene, q, error_norm, stalled, iterations) -> tuple[str, str]:
    if not stalled:
        return "not_converged", (
            f"the hands did not reach the hooks in {iterations} iterations (error {error_norm:.2g})"
        )
    at_limit = joints_at_limits(scene, q)
    if at_limit:
        return (
            "joint_limits",
            f"the hands cannot reach the hooks within the limits of {', '.join(at_limit)}",
        )
    return (
        "unreachable",
        f"the hooks are out of the hands' reach (error stalled at {error_norm:.2g})",
    )


def joints_at_limits(scene: Scene, q: np.ndarray, margin: float = 1e-6) -> list[str]:
    """Names of the joints at q within `margin` of a limit (where an IK that stalled is
    held, or where an opening of the hands ends)."""
    return [
        name
        for name, value, low, high in zip(scene.joint_names, q, scene.lower, scene.upper)
        if value <= low + margin or value >= high - margin
    ]


def hand_errors(scene: Scene, q: np.ndarray, cube: pin.SE3 | Placement) -> HandErrors:
    """Distance and angle from each hand frame at q to its hook on the cube at `cube`."""
    hands = scene.hand_placements(q)
    hooks = scene.hook_placements(cube)
    values = []
    for hand, hook in zip(hands, hooks):
        relative = hand.actInv(hook)  # the hook seen from the hand: its norms are the errors
        offset, rotation = relative.translation, pin.log3(relative.rotation)
        values += [math.sqrt(offset @ offset), math.sqrt(rotation @ rotation)]
    return HandErrors(*values)


def verify_grasp(
    scene: Scene,
    q: np.ndarray,
    cube: pin.SE3 | Placement,
    tolerances: GraspTolerances = GraspTolerances(),
    check_collisions: bool = True,
    explain: bool = True,
) -> GraspVerdict:
    """Independently check a grasp: hands on the hooks, joints within limits, no collision.

    `reason` is "ok", "off_hooks", "joint_limits" or "collision".
    """
    errors = hand_errors(scene, q, cube)
    if not math.isfinite(q.sum()):
        return GraspVerdict(False, "off_hooks", "the configuration is not finite", errors)
    if errors.worst_position > tolerances.position or errors.worst_rotation > tolerances.rotation:
        return GraspVerdict(
            False,
            "off_hooks",
            f"hands off the hooks by {errors.worst_position * 1e3:.2f} mm / "
            f"{errors.worst_rotation:.4f} rad",
            errors,
        )
    if not scene.within_limits(q):
        violations = scene.limit_violations(q)
        return GraspVerdict(
            False,
            "joint_limits",
            f"outside the limits of {', '.join(violations)}",
            errors,
            limit_violations=tuple(violations),
        )
    if check_collisions and scene.collides(q, cube):
        if not explain:
            return GraspVerdict(False, "collision", "collision", errors)
        pairs = tuple(scene.collision_pairs(q, cube))
        return GraspVerdict(
            False,
            "collision",
            f"collision: {format_pairs(pairs, most=4)}",
            errors,
            collision_pairs=pairs,
        )
    return GraspVerdict(
        True, "ok", "both hands on their hooks, within limits, collision free", errors
    )
