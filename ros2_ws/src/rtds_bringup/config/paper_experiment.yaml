# Section 6 of the paper: the physical rig (SI units).
# Steel beam 1 m x 50 mm x 5 mm, clamped-free. E and rho are not stated in the paper: the usual
# values for steel are assumed (210 GPa, 7850 kg/m^3).
/**:
  ros__parameters:
    units: SI
    sample_period_s: 0.001
    beam:
      youngs_modulus_pa: 2.1e+11
      density_kg_per_m3: 7850.0
      length_m: 1.0
      width_m: 0.05
      thickness_m: 0.005
    msd:
      mass_kg: 5.0
      damping_n_s_per_m: 1.0
      stiffness_n_per_m: 3500.0
    forcing:
      amplitude_n: 6.0
      frequency_hz: 2.0
    transfer:
      delay_s: 0.017
