description: "Open channel, supercritical (paper fig. 7; physics.md 5.3): Fr = 4.1, Re = 2.0e4, water H = 0.0134 m, U = 1.49 m/s; periodic 4.2 H x 2.0 H, dx = H/10 (8,400 fluid particles; the paper's 157,500: --dx 0.000504)"
scene:
  case: open_channel
  dim: 3
  dx: 0.00134            # H/10: 42 x 10 x 20 fluid particles; the paper's dx = H/26.6 is --dx 0.000504
  h_factor: 1.3          # h / dx (physics.md 3.1)
  depth: 0.0134          # H [m]: Re = U H / nu = 2.0e4 with Fr = U / sqrt(g H) = 4.1
  bulk_velocity: 1.49    # target bulk velocity U [m/s]; the slope S = u*^2/(g H) follows from the friction law
  length_over_depth: 4.2 # periodic streamwise length / H
  width_over_depth: 2.0  # periodic spanwise width / H
  headroom: 2.0          # box top 2 H above the surface (splashes stay inside)
  fluctuation: 0.1       # initial Gaussian fluctuations, standard deviation / u* (every component)
  seed: 1                # numpy default_rng seed of the fluctuations: same seed, same run
  width_particles: 4     # unused by open_channel (the width is width_over_depth)
  walls: adami           # wall model (physics.md 3.6): adami; the dbc bed, compressed by the start's impacts and held by its rho0 floor, lifts the flow 1 dx off the bed within 1.3 L/U (docs/channel.md)
  bed: log_law           # the log-law wall stress at the bed (docs/channel.md); no_slip: no-slip bed particles
  bed_roughness: 0.0     # k_s [m]: 0 is the smooth-wall law u+ = ln(y+)/0.41 + 5.0
physics:
  method: present        # the paper's method; sph | xsph are one flag away (--method)
  cs: 0.1                # Smagorinsky constant (physics.md 3.5)
  delta: h               # filter width Delta: h or dx
  visc_mult: null        # null: the method's default (sph, xsph: 100; present: 1)
  xsph_eps: 0.5          # XSPH epsilon (Monaghan 1994)
  div_v_term: true       # the present method's -v (div v) term (paper eq. 13)
  kernel_correction: true   # the corrected kernel gradient (physics.md 4.5): without it the lattice carries the shear like a solid and the flow slides as a plug (docs/channel.md)
  delta_sph: 0.1          # delta-SPH density diffusion (physics.md 4.2): damps the particle noise that sliding over the bed lattice pumps (docs/channel.md)
  integrator: verlet     # physics.md 3.7: verlet (one pair pass a step) or symplectic (two)
  pressure: wcsph        # physics.md 3.10: wcsph (the equation of state) or dfsph (divergence-free SPH)
  dfsph_density_error: 0.01     # dfsph: the density solve's tolerance [%]
  dfsph_divergence_error: 0.1   # dfsph: the divergence solve's tolerance [%]
  dfsph_max_iterations: 100     # dfsph: the iteration cap of each solve
  dfsph_cfl: 0.4                # dfsph: dt = dfsph_cfl h / max |v|
  c0: null               # null: 10 max(1.5 U, sqrt(g H)) = 15 U = 22.4 m/s (physics.md 3.2)
  g: 9.81
  rho0: 1000.0
  nu: 1.0e-6             # water [m^2/s]
  cfl: 0.25              # acoustic time-step factor (physics.md 3.7)
  dt_fixed: null         # null: adaptive time step
time:
  t_end: 0.38            # 10 flow-through times L/U = 0.0378 s
  frame_interval: 0.01
  snapshot_interval: 0.004 # 0.11 L/U: 47 snapshots in the last half, channel-stats' default window
  probe_interval: 0.001  # simulated time between probe samples (probes.csv, with probes listed)
render:
  width: 1280
  height: 720
  vmax: 2.2              # colour scale top [m/s], about 1.5 U
  radius_factor: 0.7
run:
  arch: cpu
  precision: f32
  threads: null
  max_lost_fraction: 0.001   # the share of the fluid that may leave the domain before the run counts as diverged
