# TurtleBot3 Burger (ROBOTIS). Velocities: TurtleBot3 specifications (max translational 0.22 m/s,
# max rotational 2.84 rad/s); wheel geometry: turtlebot3_description / OpenCR firmware
# (separation 0.160 m, radius 0.033 m); accelerations: turtlebot3_navigation
# dwa_local_planner_params_burger.yaml (acc_lim_x 2.5, acc_lim_theta 3.2).
# The wheels' top rim speed is the max translational velocity (wheel_speed_max_mps defaults to it),
# so in-place rotation is wheel-limited to 0.22 / 0.08 = 2.75 rad/s (the navigation stack's
# max_rot_vel for the Burger), below the 2.84 rad/s spec.
name: turtlebot3_burger
max_linear_velocity_mps: 0.22
max_angular_velocity_radps: 2.84
wheel_separation_m: 0.160
wheel_radius_m: 0.033
linear_acceleration_mps2: 2.5
angular_acceleration_radps2: 3.2
# Physics check (hmasar_ti/physics, evaluate.py --physics mujoco). Mass: TurtleBot3 specifications
# (about 1 kg); collision box: turtlebot3_description urdf/turtlebot3_burger.urdf, base_link collision
# box 0.140 x 0.140 x 0.143 m centred 0.032 m behind the wheel axle; the caster's collision 0.081 m
# behind the axle; wheels 0.018 m wide; torque: DYNAMIXEL XL430-W250 stall torque at the 11.1 V
# battery (1.4 N m). Turning in place the box's far corners sweep sqrt(0.102^2 + 0.070^2) = 0.124 m.
mass_kg: 1.0
chassis_length_m: 0.140
chassis_width_m: 0.140
chassis_height_m: 0.143
chassis_offset_m: 0.032
caster_offset_m: 0.081
wheel_width_m: 0.018
wheel_torque_max_nm: 1.4
