"""The table of each task family: furniture, objects, their default places, named regions.

Scenes of one task family share the table, the objects and their world-frame
workspace (panda and human_hand; aloha and arx), so task layouts transfer. A
robot's own place at the table is its ``embodiments.SceneSpec``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ucag_jax.sim.scenes import objects

TABLE_TOP_Z = 0.75  # m, every scene


@dataclasses.dataclass(frozen=True)
class TableLayout:
  """World-frame furniture and default placements of one task family."""

  table_center: tuple[float, float]
  table_half: tuple[float, float]
  objects: tuple[objects.ObjectSpec, ...]
  default_xy_yaw: tuple[tuple[float, float, float], ...]  # qpos0 placement of each object
  regions: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]  # name, lo, hi (world xy)
  visual_regions: tuple[str, ...]  # regions drawn on the table
  front_eye: tuple[float, float, float]
  front_target: tuple[float, float, float]


_H = TABLE_TOP_Z
# Humanoid objects sized for GR1's hand (thumb opens ~5.8 cm off the palm, closes round ~3.5-4.5 cm).
_HU_CARTON_HALF = (0.02, 0.02, 0.05)
_HU_BREAD_HALF = (0.055, 0.02, 0.045)
#: The table layout of each task family (``Family.task_family``).
LAYOUTS = {
    "single_arm": TableLayout(
        table_center=(0.0, 0.0), table_half=(0.65, 0.7),
        objects=(objects.cube("cube_red", "red"), objects.cube("cube_green", "green"),
                 objects.plate("plate_blue", "blue"), objects.plate("plate_yellow", "yellow"), objects.bread()),
        default_xy_yaw=((0.0, 0.12, 0.0), (0.12, -0.05, 0.0), (0.12, 0.1, 0.0), (-0.05, -0.1, 0.0),
                        (-0.05, 0.05, 0.0)),
        # Reached by the panda top-down (base at x = -0.45): x 0.35-0.65 m in front of it.
        regions=(("workspace", (-0.10, -0.18), (0.20, 0.18)),
                 ("centre", (-0.05, -0.08), (0.15, 0.08)),
                 ("target_left", (-0.08, 0.23), (0.18, 0.35)),
                 ("target_right", (-0.08, -0.35), (0.18, -0.23))),
        visual_regions=("target_left", "target_right"),
        front_eye=(0.85, 0.0, _H + 0.55), front_target=(-0.05, 0.0, _H + 0.08)),
    "bimanual": TableLayout(
        table_center=(0.0, 0.05), table_half=(0.62, 0.38),
        objects=(objects.cube("cube_red", "red"), objects.cube("cube_blue", "blue"),
                 objects.plate("plate_left", "white"), objects.plate("plate_right", "white"), objects.tray(),
                 objects.open_box()),
        default_xy_yaw=((-0.24, 0.18, 0.0), (0.24, 0.18, 0.0), (-0.28, 0.0, 0.0), (0.28, 0.0, 0.0),
                        (0.0, -0.08, 0.0), (0.0, 0.16, 0.0)),
        # Reached top-down by the arm on that side (aloha and arx); the centre by both.
        regions=(("left", (-0.30, -0.14), (-0.19, 0.22)),
                 ("right", (0.19, -0.14), (0.30, 0.22)),
                 ("left_plate", (-0.32, -0.06), (-0.25, 0.16)),
                 ("right_plate", (0.25, -0.06), (0.32, 0.16)),
                 ("centre_front", (-0.03, -0.10), (0.03, -0.06)),
                 ("centre_back", (-0.03, 0.14), (0.03, 0.18))),
        visual_regions=(),
        front_eye=(0.0, -0.95, _H + 0.65), front_target=(0.0, 0.08, _H + 0.05)),
    "humanoid": TableLayout(
        table_center=(0.1, 0.0), table_half=(0.3, 0.6),
        objects=(objects.bread(mass=0.15, half=_HU_BREAD_HALF), objects.carton(half=_HU_CARTON_HALF),
                 objects.tray(half_xy=(0.1, 0.07)), objects.plate("plate", "white"), objects.open_box()),
        default_xy_yaw=((0.0, 0.12, np.pi / 2), (0.0, -0.12, 0.0), (0.145, 0.0, np.pi / 2),
                        (0.14, 0.245, 0.0), (0.14, -0.245, np.pi / 2)),
        # Reached by the hands at the home waist pitch (gr1's SceneSpec home); the head camera sees from
        # about 0.35 m in front of the pelvis (x = 0): a front row for loose objects, the tray
        # behind it in the middle, plate and box on the sides.
        regions=(("front", (-0.01, -0.2), (0.01, 0.2)),
                 ("front_left", (-0.01, 0.06), (0.01, 0.2)),
                 ("front_right", (-0.01, -0.2), (0.01, -0.06)),
                 ("centre", (0.14, -0.01), (0.15, 0.01)),
                 ("left", (0.13, 0.235), (0.15, 0.255)),
                 ("right", (0.13, -0.255), (0.15, -0.235))),
        visual_regions=(),
        front_eye=(0.95, 0.0, _H + 0.6), front_target=(-0.15, 0.0, _H + 0.12)),
}

# The human hand's egocentric camera (family ``human_hand``): eye and gaze target (world, m).
EGO_EYE = (-0.62, -0.05, _H + 0.5)
EGO_TARGET = (0.03, 0.0, _H)
