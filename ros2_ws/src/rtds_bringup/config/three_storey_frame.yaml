# A three-storey shear frame (a lab's scaled building storey model) as the numerical substructure, with the rig's
# steel beam (paper_experiment.yaml) mounted on its roof as the physical substructure: floors of 2 kg, storeys of
# 4 kN/m, Rayleigh damping C = 0.293 M + 2.64e-4 K (1 % at its first two modes, 3.17 Hz and 8.88 Hz; 1.4 % at
# 12.8 Hz). The actuator follows the roof (DOF 2); the forcing acts on every floor (load vector).
# Theory (rtds_theory crossings/roots --params this file): the first destabilising crossing is at 11.8 ms
# (3.30 Hz), so the rig's 17 ms makes the test unstable; 5 ms is stable.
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
    numerical:
      mass_matrix_kg: [2.0, 0.0, 0.0,
                       0.0, 2.0, 0.0,
                       0.0, 0.0, 2.0]
      damping_matrix_n_s_per_m: [2.70118, -1.05723, 0.0,
                                 -1.05723, 2.70118, -1.05723,
                                 0.0, -1.05723, 1.64395]
      stiffness_matrix_n_per_m: [8000.0, -4000.0, 0.0,
                                 -4000.0, 8000.0, -4000.0,
                                 0.0, -4000.0, 4000.0]
      interface_dof: 2
      load_vector: [1.0, 1.0, 1.0]
    forcing:
      amplitude_n: 2.0
      frequency_hz: 2.0
    transfer:
      delay_s: 0.017
