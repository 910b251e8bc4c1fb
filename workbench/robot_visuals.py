"""The robot's meshes and link transforms, as a recording draws them.

`load_robot_visuals` reads the meshes of the scene's visual model (trimesh); a
`RobotTransforms` names each link's entity (``world/robot/<link>/.../<link>``, nested as the
kinematic tree) and computes each link's placement in its parent's frame from q samples,
in columns. Plain arrays and names: rerun itself is imported by the recorder
(workbench/record/) only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from workbench.quaternions import quaternion_product
from workbench.scene import Scene, scene_box


@dataclass(frozen=True)
class LinkVisual:
    """One mesh of the robot, ready to log: the link it moves with and its triangles."""

    joint: int
    """The joint the mesh moves with (0: fixed to the world)."""
    frame: str
    """The mesh's link (its pinocchio frame)."""
    name: str
    placement: pin.SE3
    """Placement of the mesh in its joint's frame (in the world's for joint 0)."""
    vertices: np.ndarray = field(repr=False)
    triangles: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    color: tuple[int, int, int, int] = (229, 229, 229, 255)


def load_robot_visuals(scene: Scene) -> tuple[LinkVisual, ...]:
    """The robot's meshes from the scene's visual model (trimesh reads the .dae files).

    About 0.2 s for the Nextage: a caller that records many runs of one scene loads them
    once and passes them to each `Recorder`. Meshes that cannot be read are left out.
    """
    import trimesh  # only recording needs it

    model = scene.model
    visuals = []
    for geometry in scene.visual_model.geometryObjects:
        mesh_path = geometry.meshPath
        if scene_box(geometry.name) or not mesh_path or not Path(mesh_path).is_file():
            continue
        try:
            mesh = trimesh.load(mesh_path, force="mesh")
        except Exception:  # a mesh trimesh cannot read is skipped, not fatal
            continue
        vertices = np.asarray(mesh.vertices, dtype=np.float32) * np.asarray(
            geometry.meshScale, dtype=np.float32
        )
        visuals.append(
            LinkVisual(
                joint=geometry.parentJoint,
                frame=model.frames[geometry.parentFrame].name,
                name=geometry.name,
                placement=geometry.placement.copy(),
                vertices=vertices,
                triangles=np.asarray(mesh.faces, dtype=np.uint32),
                normals=_vertex_normals(mesh),
                color=_mesh_color(mesh, geometry.meshColor),
            )
        )
    return tuple(visuals)


def _vertex_normals(mesh) -> np.ndarray:
    """Area-weighted vertex normals. trimesh's own need scipy, without which they take
    seconds per mesh (and print tracebacks)."""
    faces = np.asarray(mesh.faces)
    vertices = np.asarray(mesh.vertices, dtype=float)
    # The cross product's length is twice the face's area: a face weighs by its area.
    weighted = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], weighted)
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(lengths > 0, lengths, 1.0)).astype(np.float32)


def _mesh_color(mesh, fallback) -> tuple[int, int, int, int]:
    material = getattr(mesh.visual, "material", None)
    color = getattr(material, "main_color", None)
    if color is None and getattr(mesh.visual, "kind", None) == "vertex":
        color = np.asarray(mesh.visual.vertex_colors).reshape(-1, 4).mean(axis=0)
    if color is None:
        color = np.asarray(fallback) * 255
    return tuple(int(round(c)) for c in np.asarray(color, dtype=float)[:4])


class RobotTransforms:
    """The robot's link entities, nested as its kinematic tree (``world/robot/<link>/...``),
    and each link's placement in its parent's frame as columns computed from q samples.

    A 1-dof joint's motion is a rotation about, or a translation along, a fixed axis of its
    placement (found with pinocchio once), so the columns of every sample are a few numpy
    operations per joint, and the viewer composes the tree: 1.8 ms for 500 samples of the
    Nextage against 23 ms for pinocchio's forward kinematics sample by sample (measured),
    which remains for any other kind of joint.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.data = model.createData()
        bodies = {}
        for frame in model.frames:
            if frame.type == pin.FrameType.BODY and frame.parentJoint not in bodies:
                bodies[frame.parentJoint] = frame.name  # a joint's child link comes first
        self.entities = {0: "world/robot"}
        self.motions = []
        neutral = self.neutral = pin.neutral(model)
        for joint in range(1, model.njoints):
            name = bodies.get(joint, model.names[joint])
            self.entities[joint] = f"{self.entities[model.parents[joint]]}/{name}"
            self.motions.append(self._motion(joint, neutral))

    def _motion(self, joint: int, neutral: np.ndarray):
        """(joint, index in q, kind, q0, base placement as xyzquat, axis), of kind
        "revolute" (continuous joints too), "prismatic" or "other". q has one coordinate
        per degree of freedom (the tangent at pinocchio's neutral: `Scene.pin_q`)."""
        model, data = self.model, self.data
        jmodel = model.joints[joint]
        pin.forwardKinematics(model, data, neutral)
        base = data.liMi[joint].copy()
        kind, axis = "other", None
        if jmodel.nv == 1:
            step = np.zeros(model.nv)
            step[jmodel.idx_v] = 1.0
            pin.forwardKinematics(model, data, pin.integrate(model, neutral, step))
            motion = pin.log6(base.actInv(data.liMi[joint]))
            angular, linear = motion.angular, motion.linear
            if np.linalg.norm(linear) < 1e-9 and abs(np.linalg.norm(angular) - 1) < 1e-9:
                kind, axis = "revolute", angular.copy()
            elif np.linalg.norm(angular) < 1e-9 and abs(np.linalg.norm(linear) - 1) < 1e-9:
                kind, axis = "prismatic", base.rotation @ linear
        return joint, jmodel.idx_v, kind, 0.0, pin.SE3ToXYZQUAT(base), axis

    def visual_entity(self, visual: LinkVisual) -> str:
        if visual.joint == 0:
            return f"world/robot/{visual.frame}/{visual.name}"
        return f"{self.entities[visual.joint]}/{visual.name}"

    def transforms(self, q: np.ndarray):
        """(entity, translations (k, 3), quaternions xyzw (k, 4)) of every moving link."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        k = len(q)
        for joint, index, kind, q0, base, axis in self.motions:
            entity = self.entities[joint]
            delta = q[:, index] - q0
            if kind == "revolute":
                half = delta / 2
                relative = np.column_stack([np.outer(np.sin(half), axis), np.cos(half)])
                yield entity, np.tile(base[:3], (k, 1)), quaternion_product(base[3:], relative)
            elif kind == "prismatic":
                yield entity, base[:3] + np.outer(delta, axis), np.tile(base[3:], (k, 1))
            else:
                placements = np.empty((k, 7))
                for row, configuration in enumerate(q):
                    configuration = pin.integrate(self.model, self.neutral, configuration)
                    pin.forwardKinematics(self.model, self.data, configuration)
                    placements[row] = pin.SE3ToXYZQUAT(self.data.liMi[joint])
                yield entity, placements[:, :3], placements[:, 3:]
