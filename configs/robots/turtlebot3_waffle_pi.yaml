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
