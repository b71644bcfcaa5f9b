# The default vehicle: a 1 kg quadrotor in the class PX4 SIH and jMAVSim simulate.
# SI units; rates in rad/s. Every key is required; a scenario's vehicle_params overrides any of them.
mass_kg: 1.0
gravity_m_s2: 9.80665
hover_thrust: 0.5                 # like PX4's MPC_THR_HOVER in its simulators
thrust_time_constant_s: 0.05      # SIH's motor lag
attitude_time_constant_s: 0.15    # 1 / MC_ROLL_P (6.5)
yaw_weight: 0.4                   # MC_YAW_WEIGHT
rate_time_constant_s: 0.03        # closed-loop body-rate response
max_rate_roll_pitch_rad_s: 3.84   # 220 deg/s, MC_ROLLRATE_MAX
max_rate_yaw_rad_s: 3.49          # 200 deg/s, MC_YAWRATE_MAX
drag_n_s_m: 0.3                   # linear drag, N per m/s of air speed
gear_height_m: 0.15               # camera height above the ground when landed
radius_m: 0.25                    # clearance sphere for obstacle collisions
gyro_noise_rad_s: 0.003           # white noise per sample, 1 sigma
gyro_bias_rad_s: [0.002, -0.0015, 0.001]
accel_noise_m_s2: 0.05            # accelerometer white noise per sample, 1 sigma (jMAVSim's)
accel_bias_m_s2: [0.03, -0.02, 0.04]  # constant accelerometer bias, body FRD
