description: "Water at rest in the dam-break tank (physics.md 5.1): hydrostatic pressure, no drift"
scene:
  case: tank_at_rest
  dim: 2
  dx: 0.004
  h_factor: 1.3
  depth: 0.292           # H [m]
  tank_length: 0.584     # [m]
  width_particles: 4     # 3D only
  walls: summation       # wall model: summation (walls of summation density), dbc (dynamic boundary particles) or adami (physics.md 3.6)
  settle_time: 0.0       # [s] settle the lattice first (sph, 100 x viscosity, then v = 0); 0: start from the lattice
physics:
  method: sph
  cs: 0.1
  delta: h
  visc_mult: null
  xsph_eps: 0.5
  div_v_term: true
  kernel_correction: false
  delta_sph: null        # delta-SPH density diffusion (physics.md 4.2); null: the method's default (present 0.1, sph and xsph 0); 0: the paper's verbatim equations
  integrator: verlet     # physics.md 3.7: verlet (one pair pass a step) or symplectic (two)
  pressure: wcsph        # physics.md 3.10: wcsph (the equation of state) or dfsph (divergence-free SPH)
  dfsph_density_error: 0.01     # dfsph: the density solve's tolerance [%]
  dfsph_divergence_error: 0.1   # dfsph: the divergence solve's tolerance [%]
  dfsph_max_iterations: 100     # dfsph: the iteration cap of each solve
  dfsph_cfl: 0.4                # dfsph: dt = dfsph_cfl h / max |v|
  c0: null               # null: 10 sqrt(g H) (physics.md 3.2)
  g: 9.81
  rho0: 1000.0
  nu: 1.0e-6
  cfl: 0.25
  dt_fixed: null
time:
  t_end: 2.0
  frame_interval: 0.05
  snapshot_interval: 0.5
  probe_interval: 0.001  # simulated time between probe samples (probes.csv, with probes listed)
render:
  width: 1280
  height: 720
  vmax: 0.1
  radius_factor: 0.7
run:
  arch: cpu
  precision: f32
  threads: null
  max_lost_fraction: 0.001   # the share of the fluid that may leave the domain before the run counts as diverged
