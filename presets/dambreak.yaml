description: "2D collapsing water column (Koshizuka et al. 1995; physics.md 5.2): a = 0.146 m, 2a high, tank 4a long"
scene:
  case: dambreak
  dim: 2
  dx: 0.00365            # a / 40: 3,200 fluid particles, 1 s in about a minute on 2 cores; the paper: 0.0073
  h_factor: 1.3          # h / dx (physics.md 3.1)
  column_width: 0.146    # a [m]
  column_height: 0.292   # 2a [m]
  tank_length: 0.584     # 4a [m]
  tank_height: 1.46      # 10a: spray from the far-wall run-up overtops 4a and 8a walls [m]
  width_particles: 4     # 3D only
  walls: summation       # wall model: summation (walls of summation density), dbc (dynamic boundary particles) or adami (physics.md 3.6)
  across: walls          # 3D only
physics:
  method: sph            # sph | xsph | present (physics.md 2)
  cs: 0.1                # Smagorinsky constant (physics.md 3.5)
  delta: h               # filter width Delta: h or dx
  visc_mult: null        # null: the method's default (sph, xsph: 100; present: 1)
  xsph_eps: 0.5          # XSPH epsilon (Monaghan 1994)
  div_v_term: true       # the present method's -v (div v) term (paper eq. 13)
  kernel_correction: false   # the corrected kernel gradient (physics.md 4.5): off, as in the paper; the validation is made without it
  delta_sph: null        # delta-SPH density diffusion (physics.md 4.2); null: the method's default (present 0.1, sph and xsph 0); 0: the paper's verbatim equations
  integrator: verlet     # physics.md 3.7: verlet (one pair pass a step) or symplectic (two)
  pressure: wcsph        # physics.md 3.10: wcsph (the equation of state) or dfsph (divergence-free SPH)
  dfsph_density_error: 0.05     # dfsph: the density solve's tolerance [%]; SPlisHSPlasH's dam-break scene (physics.md 3.10)
  dfsph_divergence_error: 0.1   # dfsph: the divergence solve's tolerance [%]
  dfsph_max_iterations: 100     # dfsph: the iteration cap of each solve
  dfsph_cfl: 0.4                # dfsph: dt = dfsph_cfl h / max |v|
  c0: null               # null: 10 max(U_max, sqrt(g H)), U_max = sqrt(2 g H0) (physics.md 3.2)
  g: 9.81
  rho0: 1000.0
  nu: 1.0e-6             # water [m^2/s]
  cfl: 0.25              # acoustic time-step factor (physics.md 3.7)
  dt_fixed: null         # null: adaptive time step
time:
  t_end: 1.0
  frame_interval: 0.02   # frames at 0.1, 0.2, ... 1.0 s, the paper's instants
  snapshot_interval: 0.1
  probe_interval: 0.001  # simulated time between probe samples (probes.csv, with probes listed)
render:
  width: 1280
  height: 720
  vmax: 3.0              # colour scale top [m/s]; sqrt(2 g 2a) = 2.4 m/s
  radius_factor: 0.7     # disc radius / dx (0.7: discs cover the lattice)
run:
  arch: cpu
  precision: f32
  threads: null
  max_lost_fraction: 0.001   # the share of the fluid that may leave the domain before the run counts as diverged
