# Parameters of the beam_comfort node (ROS 2 params-file layout), at the paper's
# defaults (Table 1 of the paper; SPEC section 4). SI units throughout.
# Use: ros2 run beam_comfort_ros comfort_node --ros-args --params-file config/comfort.yaml
#      beam-comfort replay BAG --params config/comfort.yaml --out DIR
beam_comfort:
  ros__parameters:
    car:
      length_m: 13.0  # Distance l between the two supports (bogie pivots) of the car body, modelled as a free-free beam [m]
      mass_kg: 13370.0  # Car-body mass m, uniformly distributed [kg]
    suspension:
      bounce_frequency_hz: 1.3  # Rigid bounce frequency f_b of the body on its suspension [Hz]
      damping_ratio: 0.05  # Bounce damping ratio xi_b
    structure:
      rigid: false  # Rigid car body: drop all bending modes
      first_bending_frequency_hz: 8.0  # First free-free bending frequency f3 of the body [Hz]
      storage_modulus_pa: 7.0e+10  # Storage modulus E_r of the structural material [Pa]
      loss_factor: 0.01  # Structural loss factor eta (E = E_r (1 + i eta))
      flexible_modes: 6  # Number of free-free bending modes kept
      damping_model: "complex"  # Structural damping model: complex modulus or equivalent viscous (Kelvin-Voigt)
    track:
      a_v_m_rad: 6.0e-07  # ORE track level A_v used by studies (not by the live estimate) [m rad]
      omega_c_rad_m: 0.8246  # ORE corner spatial frequency Omega_c [rad/m]
      omega_r_rad_m: 0.0206  # ORE corner spatial frequency Omega_r [rad/m]
    comfort:
      positions_m: [0.0, 1.625, 3.25, 4.875, 6.5, 8.125, 9.75, 11.375, 13.0]  # Positions along the car (from the front support) where c_I is predicted [m]
      f_max_hz: 30.0  # Upper limit of the comfort integral [Hz]
      n_mv_window_s: 300.0  # Window of the EN 12299 vertical N_MV (95th percentile of the 5 s rms values of the last n_mv_window_s) [s]
    estimation:
      segment_s: 4.0  # Welch segment length [s]
      overlap: 0.5  # Welch overlap fraction of consecutive segments
      window_s: 60.0  # Averaging window: segments of the last window_s seconds make the estimate [s]
      band_hz: [1.0, 30.0]  # Temporal-frequency band [low, high] of the A_v fit [Hz]
      min_speed_mps: 5.0  # Segments slower than this are not used [m/s]
    speed:
      source: "topic"  # Where the speed comes from: the speed topic, speed.fixed_mps, or the front/rear delay
      fixed_mps: 83.333  # Speed when speed.source is fixed, and for studies [m/s]
    car_body:
      positions_m: []  # Positions (from the front support) of the car-body accelerometers car_body/imu_<i>; empty: none [m]
      validation_tolerance: 0.2  # Predicted over measured c_I farther than this from 1 at a car-body position makes the validation WARN
      use_identified: false  # Predict with the car identified from the car-body accelerometers instead of the configured one
    publish_period_s: 1.0  # Output period (data time) [s]
    sections:
      length_m: 200.0  # Length of the sections of sections.csv written by replay (the EN 13848-5 section is 200 m) [m]
