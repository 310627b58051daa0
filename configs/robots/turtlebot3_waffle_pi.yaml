# TurtleBot3 Waffle Pi (ROBOTIS). Velocities: TurtleBot3 specifications (max translational 0.26 m/s,
# max rotational 1.82 rad/s); wheel geometry: turtlebot3_description / OpenCR firmware
# (separation 0.287 m, radius 0.033 m); accelerations: turtlebot3_navigation
# dwa_local_planner_params_waffle_pi.yaml (acc_lim_x 2.5, acc_lim_theta 3.2).
# With the wheels' top rim speed equal to the max translational velocity, in-place rotation is
# wheel-limited to 0.26 / 0.1435 = 1.8118 rad/s, just below the 1.82 rad/s spec.
name: turtlebot3_waffle_pi
max_linear_velocity_mps: 0.26
max_angular_velocity_radps: 1.82
wheel_separation_m: 0.287
wheel_radius_m: 0.033
linear_acceleration_mps2: 2.5
angular_acceleration_radps2: 3.2
# Physics check (hmasar_ti/physics, evaluate.py --physics mujoco). Mass: TurtleBot3 specifications
# (about 1.8 kg); collision box: turtlebot3_description urdf/turtlebot3_waffle_pi.urdf, base_link
# collision box 0.266 x 0.266 x 0.094 m centred 0.064 m behind the wheel axle; the casters' collision
# 0.177 m behind the axle; wheels 0.018 m wide; torque: DYNAMIXEL XM430-W210 stall torque at the
# 11.1 V battery (2.7 N m). The box alone is wider than a 0.25 m cell; turning in place its far
# corners sweep sqrt(0.197^2 + 0.133^2) = 0.238 m.
mass_kg: 1.8
chassis_length_m: 0.266
chassis_width_m: 0.266
chassis_height_m: 0.094
chassis_offset_m: 0.064
caster_offset_m: 0.177
wheel_width_m: 0.018
wheel_torque_max_nm: 2.7
