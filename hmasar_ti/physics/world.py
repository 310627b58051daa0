"""The MuJoCo world of one episode: the map's walls and a differential-drive body per agent.

Frame: the export's map frame (`export.FRAME`): x east along the columns, y north (decreasing
row), the grid's lower-left corner at the origin, z up with the floor at z = 0.

Walls: every wall cell within one cell (8-neighbourhood) of a free cell becomes part of a box;
runs of such cells along a row are merged, then runs with the same columns in consecutive rows,
so a map of a few thousand wall cells is a few hundred boxes. Wall boxes are `WALL_HEIGHT_M`
high. Cells deeper inside the walls cannot be touched by a robot that starts on a free cell, so
they are left out.

Robot `tb3_<i>` (TurtleBot3 layout, from its profile; see robot.PHYSICS_KEYS):
* a free body whose origin is the midpoint of the wheel axle on the floor (TurtleBot3's
  base_footprint), heading along its x axis;
* the chassis collision box (chassis_length/width/height_m) centred chassis_offset_m behind the
  axle, its bottom CHASSIS_LIFT_M above the floor, carrying the mass that the wheels do not;
* two wheels (wheel_radius_m, wheel_width_m, WHEEL_MASS_KG each) on hinges at +-wheel_separation/2,
  with floor friction `friction` and the servo's reflected inertia WHEEL_ARMATURE;
* a caster: a small sphere caster_offset_m behind the axle with condim 1, i.e. a contact without
  friction (priority 1, so the pair takes its condim rather than the floor's), so it carries weight
  and never drags;
* one velocity actuator per wheel (a stiff servo of gain WHEEL_KV), its command (rad/s) limited to
  wheel_speed_max_mps / wheel_radius_m and its torque to wheel_torque_max_nm.

Collision classes (contype / conaffinity bits): floor 0/1, walls 2/2, wheels and caster 1/2 (the
caster 1/0), chassis 2/2: wheels and caster stand on the floor, chassis and wheels hit walls and
other robots, nothing else collides. The clearance to the walls is measured apart from the
contacts (`replay`: mj_geomDistance against the wall boxes near each robot, up to
CLEARANCE_MARGIN_M).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..export import cell_centre
from ..robot import RobotProfile

WALL_HEIGHT_M = 0.25
CHASSIS_LIFT_M = 0.008
WHEEL_MASS_KG = 0.0285       # turtlebot3_description: wheel_*_link mass
CASTER_RADIUS_M = 0.005
CASTER_MASS_KG = 0.005
WHEEL_KV = 0.5               # N m per rad/s: stiff enough that the ramp, not the servo, shapes the motion
WHEEL_ARMATURE = 0.001       # kg m^2: the geared servo's rotor inertia seen at the wheel (order of magnitude)
CLEARANCE_MARGIN_M = 0.10
TIMESTEP_S = 0.002
FRICTION = 1.0


@dataclass
class World:
    """A compiled model with the lookup tables the replay needs."""
    model: object
    data: object
    num_agents: int
    qpos_adr: list = field(default_factory=list)     # per agent: qpos address of its free joint
    actuators: list = field(default_factory=list)    # per agent: (left, right) actuator ids
    geom_agent: np.ndarray | None = None             # per geom: agent index, -1 for floor and walls
    geom_wall: np.ndarray | None = None              # per geom: True for wall boxes
    wall_boxes: list = field(default_factory=list)   # (x0, y0, x1, y1) of each wall box


def wall_rectangles(grid: np.ndarray) -> list[tuple[int, int, int, int]]:
    """(row0, col0, row1, col1) inclusive rectangles covering the wall cells next to a free cell:
    runs along rows merged, then equal runs of consecutive rows."""
    walls = np.asarray(grid) != 0
    h, w = walls.shape
    free = np.pad(~walls, 1, constant_values=False)
    near = np.zeros_like(walls)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= free[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
    keep = walls & near
    open_runs: dict[tuple[int, int], int] = {}     # (col0, col1) -> first row of the open rectangle
    rects = []
    for r in range(h + 1):
        runs = set()
        if r < h:
            c = 0
            while c < w:
                if keep[r, c]:
                    c1 = c
                    while c1 + 1 < w and keep[r, c1 + 1]:
                        c1 += 1
                    runs.add((c, c1))
                    c = c1 + 1
                else:
                    c += 1
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), run[0], r - 1, run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    return rects


def _robot_xml(i: int, profile: RobotProfile, x: float, y: float, theta: float, friction: float) -> str:
    p = profile.physics_value
    r, half = profile.wheel_radius_m, profile.half_track
    length, width, height = p("chassis_length_m"), p("chassis_width_m"), p("chassis_height_m")
    chassis_mass = p("mass_kg") - 2 * WHEEL_MASS_KG - CASTER_MASS_KG
    if chassis_mass <= 0:
        from . import PhysicsError
        raise PhysicsError(f"robot profile {profile.source}: mass_kg={p('mass_kg')} leaves no mass for the chassis "
                           f"after two wheels of {WHEEL_MASS_KG} kg")
    ww = p("wheel_width_m")
    w_max = profile.wheel_speed_max_mps / r
    tau = p("wheel_torque_max_nm")
    name = f"tb3_{i}"
    wheels = "".join(
        f'<body name="{name}_wheel_{side}" pos="0 {sign * half:.6f} {r:.6f}">'
        f'<joint name="{name}_{side}" type="hinge" axis="0 1 0" armature="{WHEEL_ARMATURE}"/>'
        f'<geom name="{name}_wheel_{side}" type="cylinder" size="{r:.6f} {ww / 2:.6f}" euler="90 0 0" '
        f'mass="{WHEEL_MASS_KG}" contype="1" conaffinity="2" friction="{friction} 0.005 0.0001" '
        f'rgba="0.1 0.1 0.1 1"/></body>'
        for side, sign in (("left", 1.0), ("right", -1.0)))
    return (
        f'<body name="{name}" pos="{x:.6f} {y:.6f} 0.0005" euler="0 0 {math.degrees(theta):.9f}">'
        f'<freejoint name="{name}_root"/>'
        f'<geom name="{name}_chassis" type="box" size="{length / 2:.6f} {width / 2:.6f} {height / 2:.6f}" '
        f'pos="{-p("chassis_offset_m"):.6f} 0 {CHASSIS_LIFT_M + height / 2:.6f}" mass="{chassis_mass:.6f}" '
        f'contype="2" conaffinity="2" rgba="0.2 0.4 0.8 0.6"/>'
        f'<geom name="{name}_caster" type="sphere" size="{CASTER_RADIUS_M}" '
        f'pos="{-p("caster_offset_m"):.6f} 0 {CASTER_RADIUS_M}" mass="{CASTER_MASS_KG}" condim="1" priority="1" '
        f'contype="1" conaffinity="0" rgba="0.5 0.5 0.5 1"/>'
        f'{wheels}</body>'), (
        "".join(f'<velocity name="{name}_{side}" joint="{name}_{side}" kv="{WHEEL_KV}" ctrllimited="true" '
                f'ctrlrange="{-w_max:.6f} {w_max:.6f}" forcelimited="true" forcerange="{-tau} {tau}"/>'
                for side in ("left", "right")))


def world_xml(grid: np.ndarray, profile: RobotProfile, starts: list[tuple[float, float, float]],
              timestep: float = TIMESTEP_S, friction: float = FRICTION) -> tuple[str, list]:
    """MJCF text of the map `grid` ((H, H), 1 = wall, row 0 = top) with one robot per start pose
    (x, y, theta in the map frame); also returns the wall boxes as (x0, y0, x1, y1) in metres."""
    grid = np.asarray(grid)
    size, cell = grid.shape[0], profile.cell_size_m
    boxes, geoms = [], []
    for k, (r0, c0, r1, c1) in enumerate(wall_rectangles(grid)):
        x0, x1 = c0 * cell, (c1 + 1) * cell
        y0, y1 = (size - 1 - r1) * cell, (size - r0) * cell
        boxes.append((x0, y0, x1, y1))
        geoms.append(f'<geom name="wall_{k}" type="box" pos="{(x0 + x1) / 2:.6f} {(y0 + y1) / 2:.6f} '
                     f'{WALL_HEIGHT_M / 2}" size="{(x1 - x0) / 2:.6f} {(y1 - y0) / 2:.6f} {WALL_HEIGHT_M / 2}" '
                     f'contype="2" conaffinity="2" rgba="0.3 0.3 0.3 1"/>')
    bodies, actuators = [], []
    for i, (x, y, theta) in enumerate(starts):
        body, act = _robot_xml(i, profile, x, y, theta, friction)
        bodies.append(body)
        actuators.append(act)
    extent = size * cell
    xml = (f'<mujoco model="hmasar_episode"><compiler angle="degree"/>'
           f'<option timestep="{timestep}" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="4"/>'
           f'<size memory="64M"/>'
           f'<worldbody><geom name="floor" type="plane" pos="{extent / 2} {extent / 2} 0" '
           f'size="{extent / 2 + 1} {extent / 2 + 1} 0.1" contype="0" conaffinity="1" friction="{friction} 0.005 0.0001"/>'
           f'{"".join(geoms)}{"".join(bodies)}</worldbody>'
           f'<actuator>{"".join(actuators)}</actuator></mujoco>')
    return xml, boxes


def build_world(grid: np.ndarray, profile: RobotProfile, starts: list[tuple[float, float, float]],
                timestep: float = TIMESTEP_S, friction: float = FRICTION) -> World:
    """Compile `world_xml` and index its free joints, actuators and geoms."""
    from . import require
    mujoco = require("mujoco")
    xml, boxes = world_xml(grid, profile, starts, timestep, friction)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    world = World(model, data, len(starts), wall_boxes=boxes)
    world.geom_agent = np.full(model.ngeom, -1, np.int64)
    world.geom_wall = np.zeros(model.ngeom, bool)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith("wall_"):
            world.geom_wall[g] = True
        elif name.startswith("tb3_") and not name.endswith("_caster"):
            world.geom_agent[g] = int(name.split("_")[1])
    for i in range(len(starts)):
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"tb3_{i}_root")
        world.qpos_adr.append(int(model.jnt_qposadr[joint]))
        world.actuators.append(tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"tb3_{i}_{s}")
                                     for s in ("left", "right")))
    mujoco.mj_forward(model, data)
    return world


def base_pose(world: World, i: int) -> tuple[float, float, float]:
    """(x, y, yaw) of agent i's base (the axle midpoint) in the map frame."""
    q = world.data.qpos
    a = world.qpos_adr[i]
    w, x, y, z = q[a + 3], q[a + 4], q[a + 5], q[a + 6]
    return float(q[a]), float(q[a + 1]), math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def start_poses(cells, map_size: int, cell_size_m: float, theta: float) -> list[tuple[float, float, float]]:
    """Start poses (x, y, theta) of agents at `cells` ((N, 2) row, col)."""
    return [(*cell_centre(int(r), int(c), map_size, cell_size_m), theta) for r, c in np.asarray(cells)]


__all__ = ["World", "wall_rectangles", "world_xml", "build_world", "base_pose", "start_poses",
           "CLEARANCE_MARGIN_M", "TIMESTEP_S"]
