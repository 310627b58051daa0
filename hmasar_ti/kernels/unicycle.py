"""Robot-level feasibility of grid steps: each (env, agent) step becomes unicycle commands (v, omega).

One launch covers every (environment, agent) step of a batch. A grid step is a stay or a move of
one cell in a cardinal direction; from the robot's current heading it is executed as

1. a rotation in place to the heading of the move (shortest turn: +-90 degrees, or 180 degrees
   taken counter-clockwise, +pi), then
2. a straight move of one cell (`cell` metres),

each segment from rest to rest with a trapezoidal velocity profile (accelerate at the limit,
cruise at the velocity limit, decelerate) or, where the distance is too short to reach the
velocity limit (d < w^2 / a), a triangular one. For a distance d, velocity limit w and
acceleration a:

    trapezoid (d >= w^2/a):  t = d/w + w/a,        peak = w
    triangle  (d <  w^2/a):  t = 2*sqrt(d/a),      peak = sqrt(d*a)

The step's minimal duration is t_rotate + t_straight; a stay, and a blocked move (the agent stays,
and the robot does not turn towards the cell it could not enter), take 0 s and are feasible.
A step is feasible when its minimal duration fits the step period (duration <= period + 1e-6 s).

Frames and codes
----------------
World frame: x = column direction (east), y = up = decreasing row (north); a ROS map_server map
has its origin at the grid's lower-left corner, so the centre of cell (row, col) on an H x W grid
is ((col + 0.5) * cell, (H - 1 - row + 0.5) * cell). The replay here works in displacements
relative to the start cell's centre (the move's target is (dcol * cell, -drow * cell)), which
keeps float32 exact and makes the kernel independent of H.

Heading (`heading`, int32, in/out) is a quarter-turn index: theta = heading * pi/2, so
0 = east (+x, action 3 = right), 1 = north (+y, action 0 = up), 2 = west (action 2 = left),
3 = south (action 1 = down). `ACTION_TO_HEADING` maps grid actions to these codes. The kernel sets
heading to the direction of each move and leaves it on stays and on non-steps.

Positions are (row, col) int32 pairs. A pair of positions further apart than one cell (e.g. an
episode reset between them) is not a grid step: its kind is -1, it is marked infeasible, has zero
duration and leaves the heading alone; the tracker counts it apart ("jumps").

Limits
------
`limits` is a float32 vector (see `L_*` and `robot.RobotProfile.limits_vector`):

    L_V, L_W            planning velocity limits: the effective limits
                        v_lim = min(max_v, v_wheel_max), w_lim = min(max_omega, v_wheel_max / (L/2))
    L_ACC, L_ALPHA      linear (m/s^2) and angular (rad/s^2) acceleration limits
    L_HALF              half the wheel separation L/2 (m)
    L_CELL              cell size (m)
    L_PERIOD            step period (s)
    L_DT                control period of the replay (s)
    L_V_CLAMP, L_W_CLAMP, L_WHEEL_CLAMP
                        the raw limits the base controller clamps commands to: |v| <= max_v,
                        |omega| <= max_omega, then each wheel's rim speed v +- omega*L/2 is
                        saturated at +-v_wheel_max (motor saturation).
    L_REPLAY            1: run the Euler replay, 0: skip it (pose errors read 0)

The wheel-speed limit |v| + |omega| * L/2 <= v_wheel_max holds with the v and omega limits; as the
two segments never move and turn at once, the peak wheel speed of a step is
max(peak_v, peak_omega * L/2).

Euler replay
------------
Per (env, agent) thread: the commands are sampled from the analytic profile at the middle of each
control period of length dt (zero-order hold over the period; the midpoint makes the held command
the mean velocity of the period on each linear piece of the profile), clamped as above, and
integrated with x += v cos(theta) dt, y += v sin(theta) dt, theta += omega dt for
ceil(duration / dt) periods (a period's command is a pure rotation or a pure translation, so the
loop runs the update specialised to v = 0 or omega = 0, which is the general one bit for bit, and
evaluates cos/sin once per straight segment). The outputs are the distance of the end position
from the target cell centre and the absolute wrapped difference of the end heading from the move's heading. With
dt = 0.01 s the error comes only from the profile's kinks (a few 1e-5 m / rad); commands planned
above the clamp limits (e.g. omega 2.84 rad/s on a Burger, whose wheels allow 2.75) show up as a
heading error. The replay is bounded to MAX_REPLAY_TICKS periods per step: a longer step is
replayed with dt stretched to duration / MAX_REPLAY_TICKS (`robot.load_robot` refuses profiles that
would need this).

Kernels
-------
`moved_cells_kernel(prev_pos, actions, blocked, new_pos)` (the evaluator's cells after a step's moves,
before the auto-reset), `unicycle_step_kernel(prev_pos, new_pos, heading, limits, out)` and, for
`robot.RobotTracker`,
`unicycle_track_kernel(prev_pos, new_pos, heading, done, limits, out, acc, team, episode, ep_acc,
ep_team, initial_heading)` which also folds each step into per-episode accumulators and, for
environments marked done, copies the finished episode's tallies into row episode[e] of ep_acc
(P, N, NUM_ACC) and ep_team (P, NUM_TEAM; T_EPISODES set to 1) when 0 <= episode[e] < P (the
evaluator's per-episode-index results, independent of the batch size), moves them into lifetime
totals and resets the heading. Both run on the CPU and CUDA backends; scratch
per thread is a handful of scalars.
"""

import math

import taichi as ti

from .movement import action_delta

# ---------------------------------------------------------------- codes and layouts
HEADING_EAST, HEADING_NORTH, HEADING_WEST, HEADING_SOUTH = 0, 1, 2, 3
# grid action (0 up, 1 down, 2 left, 3 right) -> heading code
ACTION_TO_HEADING = (HEADING_NORTH, HEADING_SOUTH, HEADING_WEST, HEADING_EAST)
HEADING_NAMES = {"east": HEADING_EAST, "north": HEADING_NORTH, "west": HEADING_WEST, "south": HEADING_SOUTH}

# limits vector
L_V, L_W, L_ACC, L_ALPHA, L_HALF, L_CELL, L_PERIOD, L_DT, L_V_CLAMP, L_W_CLAMP, L_WHEEL_CLAMP, L_REPLAY = range(12)
NUM_LIMITS = 12

# per-step outputs, out[e, n, channel] (float32)
O_DURATION = 0      # minimal duration of the step (s)
O_FEASIBLE = 1      # 1.0 when duration <= step period
O_PEAK_V = 2        # peak |v| of the profile (m/s)
O_PEAK_W = 3        # peak |omega| (rad/s)
O_PEAK_WHEEL = 4    # peak wheel rim speed max(|v|, |omega| L/2) (m/s)
O_TURN = 5          # signed quarter turns: +1 left (CCW) 90 deg, -1 right 90 deg, 2 = 180 deg (CCW), 0 none
O_POS_ERR = 6       # replay: end distance from the target cell centre (m)
O_HEAD_ERR = 7      # replay: |wrapped end heading - move heading| (rad)
O_KIND = 8          # 0 stay, 1 one-cell move, -1 not a grid step (positions more than one cell apart)
O_T_ROTATE = 9      # duration of the rotation segment (s)
O_T_STRAIGHT = 10   # duration of the straight segment (s)
NUM_OUT = 11

# per-agent accumulators acc[e, n, A_* (+ NUM_ACC for lifetime totals)] (float64)
A_STEPS, A_FEASIBLE, A_MOVES, A_FEASIBLE_MOVES, A_DURATION, A_TURNS, A_UTURNS, A_JUMPS, \
    A_MAX_POS_ERR, A_MAX_HEAD_ERR, A_MAX_WHEEL = range(11)
NUM_ACC = 11
# per-environment (team) accumulators team[e, T_* (+ NUM_TEAM)] (float64)
T_STEPS, T_FEASIBLE, T_TIME, T_MAX_STEP, T_EPISODES = range(5)
NUM_TEAM = 5

MAX_REPLAY_TICKS = 4096
FEASIBLE_TOL_S = 1e-6
HALF_PI = math.pi / 2.0
PI = math.pi
TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------- device functions
@ti.func
def _segment(d, w, a):
    """Rest-to-rest profile of distance d >= 0: (total time, peak velocity, ramp time, cruise time)."""
    t = 0.0
    peak = 0.0
    ta = 0.0
    tc = 0.0
    if d > 0.0:
        if d * a >= w * w:
            ta = w / a
            tc = d / w - ta
            peak = w
        else:
            ta = ti.sqrt(d / a)
            peak = a * ta
        t = 2.0 * ta + tc
    return t, peak, ta, tc


@ti.func
def _profile_vel(s, t, peak, ta, tc, a):
    """Velocity of a segment profile at time s from its start (0 outside [0, t])."""
    v = 0.0
    if s >= 0.0 and s < t:
        if s < ta:
            v = a * s
        elif s < ta + tc:
            v = peak
        else:
            v = a * (t - s)
        v = ti.min(v, peak)
    return v


@ti.func
def _wrap(x):
    return x - TWO_PI * ti.floor((x + PI) / TWO_PI)


@ti.func
def _step(prev_pos: ti.template(), new_pos: ti.template(),
          heading: ti.template(), limits: ti.template(),
          out: ti.template(), e, n):
    v_lim = limits[L_V]
    w_lim = limits[L_W]
    acc = limits[L_ACC]
    alpha = limits[L_ALPHA]
    half = limits[L_HALF]
    cell = limits[L_CELL]
    period = limits[L_PERIOD]
    dt = limits[L_DT]
    v_clamp = limits[L_V_CLAMP]
    w_clamp = limits[L_W_CLAMP]
    wheel_clamp = limits[L_WHEEL_CLAMP]
    replay = limits[L_REPLAY]

    dr = new_pos[e, n, 0] - prev_pos[e, n, 0]
    dc = new_pos[e, n, 1] - prev_pos[e, n, 1]
    h0 = heading[e, n] & 3
    kind = 0
    h1 = h0
    if dr == 0 and dc == 0:
        kind = 0
    elif ti.abs(dr) + ti.abs(dc) == 1:
        kind = 1
        if dr == -1:
            h1 = HEADING_NORTH
        elif dr == 1:
            h1 = HEADING_SOUTH
        elif dc == -1:
            h1 = HEADING_WEST
        else:
            h1 = HEADING_EAST
    else:
        kind = -1

    dq = (h1 - h0) & 3
    turn = 0
    if kind == 1:
        if dq == 1:
            turn = 1
        elif dq == 3:
            turn = -1
        elif dq == 2:
            turn = 2
    sgn = 1.0
    if turn < 0:
        sgn = -1.0
    rot_dist = HALF_PI * ti.cast(ti.abs(turn), ti.f32)
    lin_dist = 0.0
    if kind == 1:
        lin_dist = cell

    t_r, pk_w, ta_r, tc_r = _segment(rot_dist, w_lim, alpha)
    t_l, pk_v, ta_l, tc_l = _segment(lin_dist, v_lim, acc)
    duration = t_r + t_l
    feasible = 0.0
    if kind >= 0 and duration <= period + FEASIBLE_TOL_S:
        feasible = 1.0

    pos_err = 0.0
    head_err = 0.0
    if kind == 1 and replay > 0.5:
        n_ticks = ti.cast(ti.ceil(duration / dt), ti.i32)
        dt_eff = dt
        if n_ticks > MAX_REPLAY_TICKS:
            n_ticks = MAX_REPLAY_TICKS
            dt_eff = duration / MAX_REPLAY_TICKS
        theta0 = HALF_PI * ti.cast(h0, ti.f32)
        x = 0.0
        y = 0.0
        th = 0.0        # rotation relative to the start heading
        c = 0.0
        s = 0.0
        stale = 1
        for k in range(n_ticks):
            tm = (ti.cast(k, ti.f32) + 0.5) * dt_eff
            if tm < t_r:
                # rotation command (v = 0): clamp |omega|, then saturate the wheels' rim speeds
                # +-omega L/2: the general update (see the module doc) with v = 0, bit for bit
                w = sgn * _profile_vel(tm, t_r, pk_w, ta_r, tc_r, alpha)
                w = ti.min(ti.max(w, -w_clamp), w_clamp)
                wr = ti.min(ti.max(w * half, -wheel_clamp), wheel_clamp)
                th += (wr / half) * dt_eff
                stale = 1
            else:
                # straight command (omega = 0): both wheels at v, clamped by |v| and the wheel limit
                v = _profile_vel(tm - t_r, t_l, pk_v, ta_l, tc_l, acc)
                v = ti.min(ti.max(ti.min(ti.max(v, -v_clamp), v_clamp), -wheel_clamp), wheel_clamp)
                if stale == 1:
                    c = ti.cos(theta0 + th)
                    s = ti.sin(theta0 + th)
                    stale = 0
                x += v * c * dt_eff
                y += v * s * dt_eff
        tx = cell * ti.cast(dc, ti.f32)
        ty = -cell * ti.cast(dr, ti.f32)
        pos_err = ti.sqrt((x - tx) * (x - tx) + (y - ty) * (y - ty))
        head_err = ti.abs(_wrap(th - sgn * rot_dist))

    out[e, n, O_DURATION] = duration
    out[e, n, O_FEASIBLE] = feasible
    out[e, n, O_PEAK_V] = pk_v
    out[e, n, O_PEAK_W] = pk_w
    out[e, n, O_PEAK_WHEEL] = ti.max(pk_v, pk_w * half)
    out[e, n, O_TURN] = ti.cast(turn, ti.f32)
    out[e, n, O_POS_ERR] = pos_err
    out[e, n, O_HEAD_ERR] = head_err
    out[e, n, O_KIND] = ti.cast(kind, ti.f32)
    out[e, n, O_T_ROTATE] = t_r
    out[e, n, O_T_STRAIGHT] = t_l
    heading[e, n] = h1
    return kind, feasible, duration, turn, pos_err, head_err, ti.max(pk_v, pk_w * half)


# ---------------------------------------------------------------- kernels
@ti.kernel
def unicycle_step_kernel(prev_pos: ti.types.ndarray(dtype=ti.i32, ndim=3),
                         new_pos: ti.types.ndarray(dtype=ti.i32, ndim=3),
                         heading: ti.types.ndarray(dtype=ti.i32, ndim=2),
                         limits: ti.types.ndarray(dtype=ti.f32, ndim=1),
                         out: ti.types.ndarray(dtype=ti.f32, ndim=3)):
    for e, n in ti.ndrange(heading.shape[0], heading.shape[1]):
        _step(prev_pos, new_pos, heading, limits, out, e, n)


@ti.kernel
def unicycle_track_kernel(prev_pos: ti.types.ndarray(dtype=ti.i32, ndim=3),
                          new_pos: ti.types.ndarray(dtype=ti.i32, ndim=3),
                          heading: ti.types.ndarray(dtype=ti.i32, ndim=2),
                          done: ti.types.ndarray(dtype=ti.u8, ndim=1),
                          limits: ti.types.ndarray(dtype=ti.f32, ndim=1),
                          out: ti.types.ndarray(dtype=ti.f32, ndim=3),
                          acc: ti.types.ndarray(dtype=ti.f64, ndim=3),
                          team: ti.types.ndarray(dtype=ti.f64, ndim=2),
                          episode: ti.types.ndarray(dtype=ti.i32, ndim=1),
                          ep_acc: ti.types.ndarray(dtype=ti.f64, ndim=3),
                          ep_team: ti.types.ndarray(dtype=ti.f64, ndim=2),
                          initial_heading: ti.i32):
    num_agents = heading.shape[1]
    num_episodes = ep_acc.shape[0]
    for e in range(heading.shape[0]):
        step_max = 0.0
        all_ok = 1.0
        any_step = 0
        for n in range(num_agents):
            kind, feasible, duration, turn, pos_err, head_err, wheel = _step(
                prev_pos, new_pos, heading, limits, out, e, n)
            if kind < 0:
                acc[e, n, A_JUMPS] = acc[e, n, A_JUMPS] + 1.0
            else:
                any_step = 1
                acc[e, n, A_STEPS] = acc[e, n, A_STEPS] + 1.0
                acc[e, n, A_FEASIBLE] = acc[e, n, A_FEASIBLE] + feasible
                acc[e, n, A_DURATION] = acc[e, n, A_DURATION] + duration
                if kind == 1:
                    acc[e, n, A_MOVES] = acc[e, n, A_MOVES] + 1.0
                    acc[e, n, A_FEASIBLE_MOVES] = acc[e, n, A_FEASIBLE_MOVES] + feasible
                if turn != 0:
                    acc[e, n, A_TURNS] = acc[e, n, A_TURNS] + 1.0
                if turn == 2:
                    acc[e, n, A_UTURNS] = acc[e, n, A_UTURNS] + 1.0
                acc[e, n, A_MAX_POS_ERR] = ti.max(acc[e, n, A_MAX_POS_ERR], ti.cast(pos_err, ti.f64))
                acc[e, n, A_MAX_HEAD_ERR] = ti.max(acc[e, n, A_MAX_HEAD_ERR], ti.cast(head_err, ti.f64))
                acc[e, n, A_MAX_WHEEL] = ti.max(acc[e, n, A_MAX_WHEEL], ti.cast(wheel, ti.f64))
                step_max = ti.max(step_max, duration)
                all_ok = ti.min(all_ok, feasible)
        if any_step == 1:
            team[e, T_STEPS] = team[e, T_STEPS] + 1.0
            team[e, T_FEASIBLE] = team[e, T_FEASIBLE] + all_ok
            team[e, T_TIME] = team[e, T_TIME] + step_max
            team[e, T_MAX_STEP] = ti.max(team[e, T_MAX_STEP], ti.cast(step_max, ti.f64))
        if done[e] != 0:
            # the finished episode's tallies, keyed by its index, where that index is recorded
            idx = episode[e]
            keep = 0
            if idx >= 0:
                if idx < num_episodes:
                    keep = 1
            if keep == 1:
                for n in range(num_agents):
                    for ch in range(NUM_ACC):
                        ep_acc[idx, n, ch] = acc[e, n, ch]
                for ch in range(NUM_TEAM):
                    if ch == T_EPISODES:
                        ep_team[idx, ch] = 1.0
                    else:
                        ep_team[idx, ch] = team[e, ch]
            for n in range(num_agents):
                for ch in range(NUM_ACC):
                    cur = acc[e, n, ch]
                    if ch >= A_MAX_POS_ERR:
                        acc[e, n, NUM_ACC + ch] = ti.max(acc[e, n, NUM_ACC + ch], cur)
                    else:
                        acc[e, n, NUM_ACC + ch] = acc[e, n, NUM_ACC + ch] + cur
                    acc[e, n, ch] = 0.0
                heading[e, n] = initial_heading
            for ch in range(NUM_TEAM):
                cur = team[e, ch]
                if ch == T_MAX_STEP:
                    team[e, NUM_TEAM + ch] = ti.max(team[e, NUM_TEAM + ch], cur)
                elif ch == T_EPISODES:
                    team[e, NUM_TEAM + ch] = team[e, NUM_TEAM + ch] + 1.0
                else:
                    team[e, NUM_TEAM + ch] = team[e, NUM_TEAM + ch] + cur
                team[e, ch] = 0.0


@ti.kernel
def moved_cells_kernel(prev_pos: ti.types.ndarray(dtype=ti.i32, ndim=3),
                       actions: ti.types.ndarray(dtype=ti.i32, ndim=2),
                       blocked: ti.types.ndarray(dtype=ti.u8, ndim=2),
                       new_pos: ti.types.ndarray(dtype=ti.i32, ndim=3)):
    for e, n in ti.ndrange(prev_pos.shape[0], prev_pos.shape[1]):
        d = ti.math.ivec2(0, 0)
        if blocked[e, n] == 0:
            d = action_delta(actions[e, n])   # the movement kernel's own action table
        new_pos[e, n, 0] = prev_pos[e, n, 0] + d[0]
        new_pos[e, n, 1] = prev_pos[e, n, 1] + d[1]
