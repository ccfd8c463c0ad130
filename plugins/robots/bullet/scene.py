"""Scenes for the robots: a table, objects from a YAML catalogue, obstacles, grasp outcomes.

Objects are primitive PyBullet bodies made from the catalogue (``objects.yaml`` next to this
module, or a file named in the config): no mesh files. A scene can also be generated at random
from the robot's seeded generator (object poses on the table, obstacles), for benchmarks.

:class:`GraspMonitor` decides whether a grasp succeeded by the issue's rule: the object lifted at
least 5 cm above where it rested and then held for 2 s while moving less than 1 cm relative to
the hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "ObjectSpec",
    "SceneObject",
    "SceneConfig",
    "Scene",
    "GraspMonitor",
    "RENAMED_OBJECTS",
    "load_catalogue",
]

CATALOGUE = Path(__file__).with_name("objects.yaml")


class ObjectSpec(BaseModel):
    """One catalogue entry: a primitive shape with mass and friction (mass 0 = static)."""

    model_config = ConfigDict(extra="forbid")

    shape: Literal["box", "cylinder", "sphere"] = Field(description="Primitive shape.")
    size: tuple[float, float, float] | None = Field(
        None, description="Box full extents x, y, z (m)."
    )
    radius: float | None = Field(None, gt=0, description="Cylinder/sphere radius (m).")
    height: float | None = Field(None, gt=0, description="Cylinder height (m).")
    mass: float = Field(ge=0, description="Mass (kg); 0 makes a static body.")
    friction: float = Field(0.8, ge=0, description="Lateral friction coefficient.")
    rgba: tuple[float, float, float, float] = Field(
        (0.7, 0.7, 0.7, 1.0), description="Colour (for the GUI, cameras and recording)."
    )

    def half_height(self) -> float:
        """Half the object's height when standing on its base (m)."""
        if self.shape == "box":
            assert self.size is not None
            return self.size[2] / 2
        if self.shape == "cylinder":
            assert self.height is not None
            return self.height / 2
        assert self.radius is not None
        return self.radius

    def footprint_radius(self) -> float:
        """Radius of a circle that holds the object's footprint (for non-overlapping placement)."""
        if self.shape == "box":
            assert self.size is not None
            return 0.5 * math.hypot(self.size[0], self.size[1])
        assert self.radius is not None
        return self.radius


RENAMED_OBJECTS = {
    "seed004_box": "carton",
    "seed004_can": "drink_can",
    "seed004_block": "wooden_block",
    "seed004_ball": "soft_ball",
}
"""Catalogue names of sparsectl 0.1 and what they are called now (accepted for one release)."""


def _current_name(name: str, catalogue: dict[str, ObjectSpec]) -> str:
    """The catalogue name for ``name``, with a DeprecationWarning for a 0.1 name."""
    new = RENAMED_OBJECTS.get(name)
    if new is not None and name not in catalogue and new in catalogue:
        import warnings

        warnings.warn(
            f"object {name!r} is now called {new!r} in the catalogue (the old name goes in 0.3)",
            DeprecationWarning,
            stacklevel=3,
        )
        return new
    return name


def load_catalogue(path: str | Path | None = None) -> dict[str, ObjectSpec]:
    """Read an object catalogue (YAML mapping name -> spec); the built-in one by default."""
    import yaml

    file = Path(path) if path is not None else CATALOGUE
    with open(file, encoding="utf-8") as fh:
        raw = yaml.safe_load(fh) or {}
    if not isinstance(raw, dict):
        raise ValueError(f"{file}: an object catalogue must be a mapping of name -> spec")
    out = {}
    for name, spec in raw.items():
        try:
            out[str(name)] = ObjectSpec.model_validate(spec)
        except Exception as exc:  # pydantic's message names the field
            raise ValueError(f"{file}: object {name!r}: {exc}") from exc
        s = out[str(name)]
        if s.shape == "box" and s.size is None:
            raise ValueError(f"{file}: object {name!r}: a box needs size")
        if s.shape in ("cylinder", "sphere") and s.radius is None:
            raise ValueError(f"{file}: object {name!r}: a {s.shape} needs radius")
        if s.shape == "cylinder" and s.height is None:
            raise ValueError(f"{file}: object {name!r}: a cylinder needs height")
    return out


class SceneObject(BaseModel):
    """An object placed in the scene."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(description="Catalogue entry (e.g. water_bottle, eraser, red_target).")
    label: str | None = Field(None, description="Instance name in the scene (default: name).")
    position: tuple[float, float] = Field(
        (0.0, 0.0), description="x, y on the table top (m, world frame); z is set from its size."
    )
    yaw: float = Field(0.0, description="Rotation about the vertical (rad).")
    stand: Literal["flat", "side", "end"] = Field(
        "flat",
        description="Which face a box rests on: 'flat' as catalogued (its x-y face down), "
        "'side' turned a quarter about its x axis (x-z face down: its y and z extents swap), "
        "'end' a quarter about its y axis (y-z face down: x and z swap).",
    )

    def resting(self, spec: ObjectSpec) -> ObjectSpec:
        """``spec`` as this object rests: a box's extents in the order its ``stand`` gives."""
        if self.stand == "flat":
            return spec
        if spec.shape != "box" or spec.size is None:
            raise ValueError(
                f"scene object {self.name!r}: stand {self.stand!r} is for boxes, not a {spec.shape}"
            )
        x, y, z = spec.size
        size = (x, z, y) if self.stand == "side" else (z, y, x)
        return spec.model_copy(update={"size": size})


class SceneConfig(BaseModel):
    """The world around a robot."""

    model_config = ConfigDict(extra="forbid")

    table: bool = Field(True, description="Put a table in the scene.")
    table_height: float = Field(0.72, gt=0, le=1.5, description="Table top height (m).")
    table_size: tuple[float, float] = Field(
        (0.8, 1.2), description="Table top x and y extents (m), centred at the origin."
    )
    objects: list[SceneObject] = Field(default_factory=list, description="Objects to place.")
    random_objects: list[str] = Field(
        default_factory=list,
        description="Catalogue entries placed at random (seeded) poses on the table.",
    )
    random_obstacles: int = Field(0, ge=0, le=20, description="Random static obstacles.")
    random_region: tuple[float, float, float, float] = Field(
        (0.2, 0.55, -0.3, 0.3), description="x_min, x_max, y_min, y_max for random placement (m)."
    )
    catalogue: str | None = Field(None, description="Object catalogue YAML (default: built-in).")
    friction: float = Field(0.6, ge=0, description="Table lateral friction.")


@dataclass
class Scene:
    """The bodies of a built scene. ``bodies`` maps instance labels to PyBullet body ids."""

    sim: Any
    config: SceneConfig
    bodies: dict[str, int] = field(default_factory=dict)
    specs: dict[str, ObjectSpec] = field(default_factory=dict)
    table_id: int | None = None

    @property
    def surface_z(self) -> float:
        """Height of the surface objects stand on (table top, or the floor at 0)."""
        return self.config.table_height if self.config.table else 0.0

    def build(self, rng: np.random.Generator) -> Scene:
        """Create the floor, table and objects (fixed ones first, then the random ones)."""
        sim = self.sim
        cfg = self.config
        catalogue = load_catalogue(cfg.catalogue)
        plane = sim.createCollisionShape(sim.GEOM_PLANE)
        self.bodies["floor"] = sim.createMultiBody(0, plane)
        if cfg.table:
            half = [cfg.table_size[0] / 2, cfg.table_size[1] / 2, 0.02]
            col = sim.createCollisionShape(sim.GEOM_BOX, halfExtents=half)
            vis = sim.createVisualShape(
                sim.GEOM_BOX, halfExtents=half, rgbaColor=[0.6, 0.45, 0.3, 1]
            )
            self.table_id = sim.createMultiBody(0, col, vis, [0, 0, cfg.table_height - 0.02])
            sim.changeDynamics(self.table_id, -1, lateralFriction=cfg.friction)
            self.bodies["table"] = self.table_id
            self.specs["table"] = ObjectSpec(
                shape="box",
                size=(cfg.table_size[0], cfg.table_size[1], 0.04),
                mass=0,
                rgba=(0.6, 0.45, 0.3, 1.0),
            )
        placed: list[tuple[float, float, float]] = []
        for obj in cfg.objects:
            name = _current_name(obj.name, catalogue)
            if name not in catalogue:
                raise ValueError(
                    f"scene object {obj.name!r} is not in the catalogue "
                    f"(known: {', '.join(sorted(catalogue))})"
                )
            spec = obj.resting(catalogue[name])
            self._add(obj.label or obj.name, spec, obj.position, obj.yaw)
            placed.append((*obj.position, spec.footprint_radius()))
        x0, x1, y0, y1 = cfg.random_region
        randoms = list(cfg.random_objects) + ["obstacle"] * cfg.random_obstacles
        for k, given in enumerate(randoms):
            name = _current_name(given, catalogue)
            if name not in catalogue:
                raise ValueError(f"random object {name!r} is not in the catalogue")
            spec = catalogue[name]
            r = spec.footprint_radius()
            for _ in range(200):  # rejection sampling of a free spot
                x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
                if all(math.hypot(x - px, y - py) > r + pr + 0.01 for px, py, pr in placed):
                    break
            else:
                raise ValueError(f"no free spot for random object {name!r} in {cfg.random_region}")
            placed.append((x, y, r))
            label = f"{name}_{k}"
            self._add(label, spec, (x, y), float(rng.uniform(-math.pi, math.pi)))
        return self

    def _add(self, label: str, spec: ObjectSpec, xy: tuple[float, float], yaw: float) -> int:
        sim = self.sim
        if label in self.bodies:
            raise ValueError(f"two scene objects are labelled {label!r}; give one a label")
        if spec.shape == "box":
            assert spec.size is not None
            half = [s / 2 for s in spec.size]
            col = sim.createCollisionShape(sim.GEOM_BOX, halfExtents=half)
            vis = sim.createVisualShape(sim.GEOM_BOX, halfExtents=half, rgbaColor=spec.rgba)
        elif spec.shape == "cylinder":
            col = sim.createCollisionShape(
                sim.GEOM_CYLINDER, radius=spec.radius, height=spec.height
            )
            vis = sim.createVisualShape(
                sim.GEOM_CYLINDER, radius=spec.radius, length=spec.height, rgbaColor=spec.rgba
            )
        else:
            col = sim.createCollisionShape(sim.GEOM_SPHERE, radius=spec.radius)
            vis = sim.createVisualShape(sim.GEOM_SPHERE, radius=spec.radius, rgbaColor=spec.rgba)
        z = self.surface_z + spec.half_height() + 1e-4
        quat = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
        body = sim.createMultiBody(spec.mass, col, vis, [xy[0], xy[1], z], quat)
        sim.changeDynamics(
            body, -1, lateralFriction=spec.friction, rollingFriction=1e-4, spinningFriction=1e-3
        )
        self.bodies[label] = body
        self.specs[label] = spec
        return body

    def pose(self, label: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and orientation quaternion (x, y, z, w) of a scene body."""
        if label not in self.bodies:
            raise KeyError(f"no scene object {label!r} (have: {', '.join(self.bodies)})")
        pos, orn = self.sim.getBasePositionAndOrientation(self.bodies[label])
        return np.array(pos), np.array(orn)

    def label_of(self, body: int) -> str | None:
        for label, b in self.bodies.items():
            if b == body:
                return label
        return None


@dataclass
class GraspMonitor:
    """Grasp outcome of one object held by a robot link (the hand or gripper frame).

    Success: the object rose at least ``lift_m`` above its resting height and then stayed lifted
    for ``hold_s`` seconds while moving less than ``slip_m`` relative to the hand frame.
    """

    label: str
    rest_z: float
    lift_m: float = 0.05
    hold_s: float = 2.0
    slip_m: float = 0.01
    held_for: float = 0.0
    max_lift: float = 0.0
    slip: float = 0.0
    success: bool = False
    _anchor: np.ndarray | None = None

    def update(
        self, dt: float, obj_pos: np.ndarray, hand_pos: np.ndarray, hand_rot: np.ndarray
    ) -> None:
        """Feed one physics step: object world position, hand frame position and rotation."""
        lift = float(obj_pos[2] - self.rest_z)
        self.max_lift = max(self.max_lift, lift)
        rel = hand_rot.T @ (obj_pos - hand_pos)
        if lift >= self.lift_m:
            if self._anchor is None:
                self._anchor = rel
                self.held_for = 0.0
            self.held_for += dt
            self.slip = max(self.slip, float(np.linalg.norm(rel - self._anchor)))
            if self.held_for >= self.hold_s and self.slip <= self.slip_m:
                self.success = True
        elif not self.success:
            # dropped before the hold finished: start over when it is lifted again
            self._anchor = None
            self.held_for = 0.0
            self.slip = 0.0

    def metrics(self) -> dict[str, Any]:
        return {
            "object": self.label,
            "success": bool(self.success),
            "max_lift_m": round(self.max_lift, 5),
            "held_s": round(self.held_for, 4),
            "slip_m": round(self.slip, 5),
        }
