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
