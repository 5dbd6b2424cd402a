"""The free objects of the tabletop scenes, built from boxes and capsules only.

An :class:`ObjectSpec` is an :class:`ObjectInfo` (what task code reads: sizes,
support heights, handles) plus its geoms; :mod:`.compose` adds them to a scene
with the collision classes of the scene docstring (``ucag_jax.sim.scenes``).
"""

from __future__ import annotations

import dataclasses

import mujoco

BOX = mujoco.mjtGeom.mjGEOM_BOX
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
PLANE = mujoco.mjtGeom.mjGEOM_PLANE
#: Object kinds that exclude each other's collisions (layouts keep them apart).
CONTAINERS = ("plate", "tray", "box")

@dataclasses.dataclass(frozen=True)
class ObjectInfo:
  """A free object of a scene (one body, one freejoint, both named ``name``).

  The body origin is the centre of the object's bounding box, axis-aligned in
  the body frame, so an upright object rests on a surface at height ``h`` with
  its origin at ``h + half_extents[2]``.

  Attributes:
    name: body and freejoint name, e.g. ``"cube_red"``.
    kind: ``"cube" | "plate" | "bread" | "tray" | "box" | "carton"``.
    colour: colour word used in instructions (``None`` for bread, tray, box).
    half_extents: ``(3,)`` bounding-box half sizes in the body frame (m).
    support_z: height above the body origin of the surface things rest on
      (plate and tray top, box floor) (m).
    inner_half: ``(2,)`` half sizes (x, y, body frame) of the area inside
      which something counts as on / in this object (m).
    wall_top_z: height above the body origin of the box rim (m; = support_z
      for flat objects).
    mass: kg.
    handles: body-frame points where a gripper takes the object (the tray's
      two handle walls, -x end first); empty for other objects.
  """

  name: str
  kind: str
  colour: str | None
  half_extents: tuple[float, float, float]
  support_z: float
  inner_half: tuple[float, float]
  wall_top_z: float
  mass: float
  handles: tuple[tuple[float, float, float], ...] = ()

  @property
  def rest_z(self) -> float:
    """Origin height above a supporting surface when the object rests upright (m)."""
    return self.half_extents[2]


@dataclasses.dataclass(frozen=True)
class Geom:
  type: int
  size: tuple[float, ...]
  pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
  quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
  role: str = "solid"  # "solid" | "upper" | "visual"
  material: str = ""


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
  info: ObjectInfo
  geoms: tuple[Geom, ...]


COLOURS = {  # rgba of the object materials
    "red": (0.85, 0.12, 0.10, 1.0), "green": (0.15, 0.65, 0.20, 1.0), "blue": (0.15, 0.30, 0.85, 1.0),
    "yellow": (0.95, 0.80, 0.15, 1.0), "white": (0.92, 0.92, 0.90, 1.0), "orange": (0.95, 0.50, 0.10, 1.0),
}
MATERIALS = {
    "floor": (0.35, 0.36, 0.38, 1.0), "table": (0.62, 0.47, 0.33, 1.0), "table_leg": (0.3, 0.25, 0.2, 1.0),
    "bread_crust": (0.72, 0.45, 0.20, 1.0), "bread_top": (0.60, 0.34, 0.14, 1.0),
    "tray": (0.25, 0.35, 0.45, 1.0), "box": (0.70, 0.55, 0.35, 1.0), "carton": (0.95, 0.95, 0.95, 1.0),
    "carton_band": (0.20, 0.45, 0.85, 1.0), "region": (0.82, 0.80, 0.72, 1.0),
    **{f"obj_{c}": rgba for c, rgba in COLOURS.items()},
}


def cube(name: str, colour: str, half: float = 0.02, mass: float = 0.05) -> ObjectSpec:
  info = ObjectInfo(name, "cube", colour, (half, half, half), half, (half, half), half, mass)
  return ObjectSpec(info, (Geom(BOX, (half, half, half), material=f"obj_{colour}"),))


def plate(name: str, colour: str, half_xy: float = 0.065, half_z: float = 0.005,
           mass: float = 0.15) -> ObjectSpec:
  """A flat square plate: one colliding slab plus a low visual rim."""
  rim_t, rim_h = 0.004, 0.003
  info = ObjectInfo(name, "plate", colour, (half_xy, half_xy, half_z), half_z,
                    (half_xy - 0.005, half_xy - 0.005), half_z, mass)
  mat = f"obj_{colour}"
  geoms = [Geom(BOX, (half_xy, half_xy, half_z), material=mat)]
  for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
    size = (rim_t, half_xy, rim_h) if sx else (half_xy, rim_t, rim_h)
    geoms.append(Geom(BOX, size, (sx * (half_xy - rim_t), sy * (half_xy - rim_t), half_z + rim_h - 0.001),
                       role="visual", material=mat))
  return ObjectSpec(info, tuple(geoms))


def bread(name: str = "bread", mass: float = 0.08,
           half: tuple[float, float, float] = (0.07, 0.032, 0.03)) -> ObjectSpec:
  """A loaf: a flat-bottomed box with a capsule crust along x (no rolling); ``half`` (3,) its
  half extents (the crust radius is ``half[1] - 0.004``, the box up to 4 mm above its axis)."""
  hx, hy, hz = half
  r = hy - 0.004
  box_hz = 0.5 * (2 * hz - r + 0.004)
  geoms = (
      Geom(BOX, (hx, hy, box_hz), (0.0, 0.0, -hz + box_hz), material="bread_crust"),
      Geom(CAPSULE, (r, hx - r), (0.0, 0.0, hz - r), (0.70710678, 0.0, 0.70710678, 0.0),
            material="bread_top"),
  )
  info = ObjectInfo(name, "bread", None, (hx, hy, hz), hz, (hx, hy), hz, mass)
  return ObjectSpec(info, geoms)


def carton(name: str = "carton", mass: float = 0.12,
            half: tuple[float, float, float] = (0.028, 0.028, 0.05)) -> ObjectSpec:
  """A milk carton: a box; ``half`` (3,) its half extents."""
  hx, hy, hz = half
  geoms = (Geom(BOX, (hx, hy, hz), material="carton"),
           Geom(BOX, (hx + 0.0005, hy + 0.0005, 0.012), (0, 0, 0.01), role="visual", material="carton_band"))
  return ObjectSpec(ObjectInfo(name, "carton", None, (hx, hy, hz), hz, (hx, hy), hz, mass), geoms)


def tray(name: str = "tray", half_xy: tuple[float, float] = (0.16, 0.11), mass: float = 0.3) -> ObjectSpec:
  """A flat tray with a vertical handle wall at each x end (grasped from above)."""
  hx, hy = half_xy
  base_hz, handle_t, handle_hz = 0.006, 0.012, 0.02
  geoms = [Geom(BOX, (hx, hy, base_hz), (0.0, 0.0, -handle_hz + base_hz), material="tray")]
  for s in (1, -1):
    geoms.append(Geom(BOX, (handle_t, 0.6 * hy, handle_hz - base_hz),
                       (s * (hx - handle_t), 0.0, base_hz), role="upper", material="tray"))
  for s in (1, -1):  # low side rims, visual only
    geoms.append(Geom(BOX, (hx - 2 * handle_t, 0.004, 0.004),
                       (0.0, s * (hy - 0.004), -handle_hz + 2 * base_hz + 0.003), role="visual", material="tray"))
  support = -handle_hz + 2 * base_hz
  handles = ((-(hx - handle_t), 0.0, base_hz), (hx - handle_t, 0.0, base_hz))
  info = ObjectInfo(name, "tray", None, (hx, hy, handle_hz), support, (hx - 2 * handle_t - 0.005, hy - 0.01),
                    support, mass, handles)
  return ObjectSpec(info, tuple(geoms))


def open_box(name: str = "box", half: tuple[float, float, float] = (0.09, 0.07, 0.03),
              mass: float = 0.2) -> ObjectSpec:
  """An open-top box: a floor slab and four walls (5 boxes)."""
  hx, hy, hz = half
  t = 0.005  # half thickness of floor and walls
  geoms = [Geom(BOX, (hx, hy, t), (0.0, 0.0, -hz + t), material="box")]
  wall_hz = hz - t
  for s in (1, -1):
    geoms.append(Geom(BOX, (t, hy, wall_hz), (s * (hx - t), 0.0, t), role="upper", material="box"))
    geoms.append(Geom(BOX, (hx - 2 * t, t, wall_hz), (0.0, s * (hy - t), t), role="upper", material="box"))
  floor_top = -hz + 2 * t
  info = ObjectInfo(name, "box", None, half, floor_top, (hx - 2 * t, hy - 2 * t), hz, mass)
  return ObjectSpec(info, tuple(geoms))

