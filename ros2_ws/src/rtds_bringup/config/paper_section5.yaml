# Section 5 of the paper: eq. (2.6) in the equation's own (nondimensional) time unit.
# v defaults to mu_star * beta_1^4; delay is in the same time unit.
/**:
  ros__parameters:
    units: equation
    sample_period_s: 0.001
    equation:
      zeta: 0.003
      kappa: 5.4
      mu_star: 0.6
      alpha_star: 1.0
      omega: 5.0
      delay: 0.2
