# Leonard (paper 002): nominal vehicle, NLPID with Table 2 gains, paper 002 mission.
# ROS 2 parameter file: one block per node (strict: every key is declared by that node).
# Use: auv launch --params-file config/leonard.yaml   (or ros2 launch auv_control auv.launch.py)
# Generated from the parameter specs and checked by test/test_config.py.
sensors:
  ros__parameters:
    seed: 0
    pressure:
      atmospheric_pa: 101325.0
      water_density_kgpm3: 1000.0
      noise_std_pa: 20.0
      resolution_pa: 10.0
      latency_samples: 0
      dropout_probability: 0.0
      outlier_probability: 0.0
      outlier_magnitude_pa: 1000.0
    imu:
      heading_noise_std_rad: 0.008726646259971648
      attitude_noise_std_rad: 0.0014142135623730952
      noise_bandwidth_hz: 12.5
      gyro_noise_density_radps_rthz: 8.726646259971648e-05
      gyro_resolution_radps: 0.00013323124061025415
      gyro_bias_rw_radps_rts: 9.973502395922016e-07
      gyro_bias_initial_std_radps: 0.0
      accel_noise_density_mps2_rthz: 0.00392266
      accel_resolution_mps2: 0.0005985504150390625
      latency_samples: 0
      dropout_probability: 0.0
      outlier_probability: 0.0
      outlier_magnitude_rad: 0.17453292519943295
    velocity:
      enabled: false
      noise_std_mps: 0.01
      resolution_mps: 0.0
      latency_samples: 0
      dropout_probability: 0.0
      outlier_probability: 0.0
      outlier_magnitude_mps: 0.5
    validation:
      max_future_s: 1.0
observer:
  ros__parameters:
    observer: high_gain
    initial:
      from_measurement: true
      depth_m: 0.0
    wait_for_command: false
    use_velocity: false
    high_gain:
      gain_h: 12.0
      k1: 2.0
      k2: 1.0
    dynamic_gain:
      a_static: 1.5
      h1: 0.5
      h2: 1.0
      mu1: 7.2
      mu2: 9.8
      q: 1.0
      b_max: 2.0
    pressure:
      atmospheric_pa: 101325.0
      water_density_kgpm3: 1000.0
    nominal:
      heave_inertia_kg: 63.0
      heave_damping_lin_nspm: 12.6
      net_buoyancy_n: 9.0
    watchdog:
      timeout_periods: 10
      period_s: 0.04
    divergence:
      max_innovation_m: 10.0
      max_heave_mps: 50.0
      max_gain_per_s: 10000.0
      max_dynamic_gain: 1000.0
    validation:
      max_future_s: 1.0
reference:
  ros__parameters:
    trajectory: paper002
    target:
      depth_m: 0.3
      yaw_deg: 0.0
      surge_mps: 0.0
    step:
      time_s: 1.0
    ramp:
      duration_s: 10.0
    sine:
      amplitude_m: 1.0
      omega_radps: 1.0
    validation:
      max_future_s: 1.0
controller:
  ros__parameters:
    controller: nlpid
    vehicle: leonard
    allow_unstable: false
    switch:
      blend_steps: 25
    limits:
      max_force_n: 44.0
      max_torque_nm: 13.0
      max_force_rate_nps: 0.0
      max_torque_rate_nmps: 0.0
      max_fin_rate_degps: 0.0
    failsafe:
      mode: zero
      surface_force_n: 5.0
    watchdog:
      timeout_periods: 10
      period_s: 0.04
    divergence:
      max_innovation_m: 10.0
      max_heave_mps: 50.0
      max_gain_per_s: 10000.0
      max_dynamic_gain: 1000.0
    validation:
      max_future_s: 1.0
    nominal:
      heave_inertia_kg: 63.0
      heave_damping_lin_nspm: 12.6
      heave_damping_quad_ns2pm2: 104.0
      net_buoyancy_n: 9.0
      yaw_inertia_kgm2: 3.6
      yaw_damping_lin_nmsprad: 0.56
      yaw_damping_quad_nms2prad2: 20.8
    nlpid:
      compensation: true
      depth:
        b_p: 20.0
        d_p: 0.05
        mu_p: 0.1
        b_i: 15.0
        d_i: 0.25
        mu_i: 0.2
        b_d: 13.0
        d_d: 0.25
        mu_d: 0.2
        integral_limit: 2.0
      yaw:
        b_p: 4.5
        d_p: 0.015
        mu_p: 0.2
        b_i: 1.0
        d_i: 0.015
        mu_i: 0.2
        b_d: 4.0
        d_d: 0.15
        mu_d: 0.2
        integral_limit: 2.0
    nlpd:
      compensation: true
      depth:
        b_p: 20.0
        d_p: 0.05
        mu_p: 0.1
        b_d: 13.0
        d_d: 0.25
        mu_d: 0.2
      yaw:
        b_p: 4.5
        d_p: 0.015
        mu_p: 0.2
        b_d: 4.0
        d_d: 0.15
        mu_d: 0.2
    pid:
      depth:
        k_p: 296.45377964277907
        k_i: 45.471496995311945
        k_d: 39.40863072927036
        integral_limit: 2.0
      yaw:
        k_p: 129.52079651299667
        k_i: 28.78239922511037
        k_d: 18.24681143783018
        integral_limit: 2.0
    pd:
      depth:
        k_p: 296.45377964277907
        k_d: 39.40863072927036
      yaw:
        k_p: 129.52079651299667
        k_d: 18.24681143783018
    open_loop:
      thrust_n: 6.661
      stern_plane_deg: -5.465
    backstepping:
      gain_h: 1.0
      use_observer_gain: false
      b1: 2.75
      b2: 19.0322265625
      inverse_optimal: false
      beta: 2.0
      yaw:
        enabled: true
        gain_h: 1.0
    dynamic_gain:
      a1: 1.0
      a2: 0.5
      a_static: 1.5
      yaw_gain: 3.0
      reference_feedforward: false
    remus_nominal:
      mass_kg: 30.48
      weight_n: 299.0
      buoyancy_n: 306.0
      inertia_yy_kgm2: 3.45
      x_g_m: 0.0
      z_g_m: 0.0196
      x_b_m: 0.0
      z_b_m: 0.0
      x_udot_kg: -0.93
      x_uabsu_kgpm: -1.62
      x_wq_kgprad: -35.5
      x_qq_kgmprad2: -1.93
      z_wdot_kg: -35.5
      z_qdot_kgmprad: -1.93
      z_uq_kgprad: -5.22
      z_uw_kgpm: -28.6
      z_uudelta_kgpmrad: -9.64
      z_wabsw_kgpm: -131.0
      z_qabsq_kgmprad2: -0.632
      m_wdot_kgm: -1.93
      m_qdot_kgm2prad: -4.88
      m_uq_kgmprad: -2.0
      m_uw_kg: 24.0
      m_uudelta_kgprad: -6.15
      m_wabsw_kg: 3.18
      m_qabsq_kgm2prad2: -188.0
      max_fin_angle_deg: 13.6
      max_thrust_n: 10.0
    funnel_smc:
      surge:
        k0: 1.0
        k1: 5.0
        epsilon: 0.01
        beta_n: 6.0
        boundary_mps: 0.05
        funnel:
          psi0: 2.5
          psi_inf: 0.1
          rate_per_s: 0.2
          scale: 1.0
      funnel_guard: 0.1
      min_speed_mps: 0.5
      heave_is_depth_rate: false
      depth:
        c0: 0.05
        c1: 1.0
        eta_per_s: 0.3
        funnel:
          psi0: 30.0
          psi_inf: 2.0
          rate_per_s: 0.04
          scale: 0.5
        max_pitch_deg: 25.0
        integral_limit_ms: 20.0
      pitch:
        alpha0: 1.1
        alpha1: 1.1
        alpha2: 2500.0
        epsilon: 0.01
        gamma_deg: 2.0
        boundary_radps: 0.05
        funnel:
          psi0: 1.5
          psi_inf: 0.1
          rate_per_s: 0.25
          scale: 0.02
    funnel_smc_as_written:
      c0: 1.0
      c1: 0.5
      alpha0: 1.1
      alpha1: 1.1
      alpha2: 2500.0
      epsilon: 0.01
      gamma_deg: 2.0
      boundary_m: 0.0
      funnel:
        psi0: 12.0
        psi_inf: 0.5
        rate_per_s: 0.1
        scale: 1.0
      reading: consistent
plant:
  ros__parameters:
    model: leonard
    seed: 0
    rate_hz: 25.0
    scheme: default
    internal_step_s: 0.005
    noise: true
    path_substeps: 1
    initial:
      floating: true
      depth_m: 0.0
      yaw_deg: 0.0
    lockstep:
      enabled: false
      clock_period_ticks: 5
      timeout_s: 2.0
    stop_after_s: 0.0
    start:
      wait_for_subscribers: 0
      wait_timeout_s: 30.0
    disturbance:
      force_z_n: 0.0
      torque_z_nm: 0.0
    scenario: nominal
    parametric:
      buoyancy_factor: 3.0
      yaw_damping_factor: 1.9
    payload:
      weight_n: 9.80665
      mass_kg: 1.0
      release_depth_m: 0.3
    current:
      mean_mps: 0.0
      std_mps: 0.05
      tau_s: 10.0
      clip: false
      min_mps: -0.2
      max_mps: 0.2
      yaw_torque_std_nm: 0.2
    leonard:
      mass_kg: 28.0
      net_buoyancy_n: 9.0
      added_mass_heave_kg: 35.0
      damping_heave_lin_nspm: 12.6
      damping_heave_quad_ns2pm2: 104.0
      inertia_yaw_kgm2: 2.0
      added_inertia_yaw_kgm2: 1.6
      damping_yaw_lin_nmsprad: 0.56
      damping_yaw_quad_nms2prad2: 20.8
      hull_height_m: 0.45
      thruster_time_constant_s: 0.05
      max_heave_force_n: 44.0
      max_yaw_torque_nm: 13.0
      process_noise_force_nrs: 0.2
      process_noise_torque_nmrs: 0.02
    tracking:
      initial_l1_m: 1.0
      initial_l2_mps: -0.5
      noise_scale: 1.0
      depth_offset_m: 10.0
    hover:
      initial_l1_m: 0.0
      initial_l2_mps: 10.0
      c_f: 0.1
      c_g: 0.1
      depth_offset_m: 10.0
    remus:
      mass_kg: 30.48
      weight_n: 299.0
      buoyancy_n: 306.0
      inertia_yy_kgm2: 3.45
      x_g_m: 0.0
      z_g_m: 0.0196
      x_b_m: 0.0
      z_b_m: 0.0
      x_udot_kg: -0.93
      x_uabsu_kgpm: -1.62
      x_wq_kgprad: -35.5
      x_qq_kgmprad2: -1.93
      x_uqdelta_kgprad2: 0.0
      x_ww_kgpm: 0.0
      x_uwdelta_kgpmrad: 0.0
      x_uudeltadelta_kgpmrad2: 0.0
      z_wdot_kg: -35.5
      z_qdot_kgmprad: -1.93
      z_uq_kgprad: -5.22
      z_uw_kgpm: -28.6
      z_uudelta_kgpmrad: -9.64
      z_wabsw_kgpm: -131.0
      z_qabsq_kgmprad2: -0.632
      m_wdot_kgm: -1.93
      m_qdot_kgm2prad: -4.88
      m_uq_kgmprad: -2.0
      m_uw_kg: 24.0
      m_uudelta_kgprad: -6.15
      m_wabsw_kg: 3.18
      m_qabsq_kgm2prad2: -188.0
      max_fin_angle_deg: 13.6
      max_fin_rate_degps: 30.0
      fin_time_constant_s: 0.1
      max_thrust_n: 10.0
      hull_diameter_m: 0.191
      process_noise_force_nrs: 0.2
      process_noise_moment_nmrs: 0.05
      initial_surge_mps: 0.0
      heave_coriolis_as_printed: false
    validation:
      max_future_s: 1.0
recorder:
  ros__parameters:
    flush_period_s: 0.5
    topics: all
    compression: true
