description: "2D dam break with a wall-pressure sensor (Buchner 2002; Colagrossi & Landrini 2003; Marrone et al. 2011): H = 0.6 m, column 2H wide, tank 5.366H long, P1 on the far wall at y = 0.2 H"
scene:
  case: dambreak
  dim: 2
  dx: 0.015              # H / 40: 3,200 fluid particles (Marrone et al. 2011 ran H/40, H/80, H/320)
  h_factor: 1.3          # h / dx (physics.md 3.1)
  column_width: 1.2      # 2H [m]
  column_height: 0.6     # H [m]
  tank_length: 3.2196    # 5.366 H [m]; the far wall's face lies at round(L / dx) dx, within dx/2 of it
  tank_height: 4.0       # open top, high enough for the run-up on the far wall (TrixiParticles.jl uses 4 m) [m]
  width_particles: 4     # 3D only
  walls: summation       # wall model (physics.md 3.6): summation walls keep the fluid 0.45 / 0.59 dx off the bed / far wall after the impact (dbc: 1.43 / 1.55) and read the load (H/40, present: P1 mean over [3, 5] 0.512, exp. 0.548)
  across: walls          # 3D only
physics:
  method: present        # sph | xsph | present (physics.md 2)
  cs: 0.1                # Smagorinsky constant (physics.md 3.5)
  delta: h               # filter width Delta: h or dx
  visc_mult: null        # null: the method's default (sph, xsph: 100; present: 1)
  xsph_eps: 0.5          # XSPH epsilon (Monaghan 1994)
  div_v_term: true       # the present method's -v (div v) term (paper eq. 13)
  kernel_correction: false   # the corrected kernel gradient (physics.md 4.5): off, as in the paper
  delta_sph: null        # delta-SPH density diffusion (physics.md 4.2); null: the method's default (present 0.1, sph and xsph 0)
  integrator: verlet     # physics.md 3.7: verlet (one pair pass a step) or symplectic (two)
  pressure: wcsph        # physics.md 3.10: wcsph (the equation of state) or dfsph (divergence-free SPH)
  dfsph_density_error: 0.01     # dfsph: the density solve's tolerance [%]
  dfsph_divergence_error: 0.1   # dfsph: the divergence solve's tolerance [%]
  dfsph_max_iterations: 100     # dfsph: the iteration cap of each solve
  dfsph_cfl: 0.4                # dfsph: dt = dfsph_cfl h / max |v|
  c0: null               # null: 10 max(U_max, sqrt(g H)), U_max = sqrt(2 g H0) = 3.43 m/s (physics.md 3.2)
  g: 9.81
  rho0: 1000.0
  nu: 1.0e-6             # water [m^2/s]
  cfl: 0.25              # acoustic time-step factor (physics.md 3.7)
  dt_fixed: null         # null: adaptive time step
time:
  t_end: 1.7312          # t sqrt(g/H) = 7: 7 sqrt(0.6 / 9.81) = 1.7312 s, past the second impact (t sqrt(g/H) = 5.8)
  frame_interval: 0.05
  snapshot_interval: 0.1
  probe_interval: 0.001  # probes.csv every 1 ms (validate dambreak_pressure samples P1 so)
render:
  width: 1280
  height: 720
  vmax: 5.0              # colour scale top [m/s]; the surge front reaches 2 sqrt(g H) = 4.9 m/s
  radius_factor: 0.7     # disc radius / dx (0.7: discs cover the lattice)
run:
  arch: cpu
  precision: f32
  threads: null
  max_lost_fraction: 0.001   # the share of the fluid that may leave the domain before the run counts as diverged
probes:                  # probes.csv; a pressure probe within dx/2 of a wall face reads the wall's load there
  - {name: P1, kind: pressure, at: [3.2196, 0.12]}   # Buchner's sensor: the far wall (5.366 H), y = 0.2 H
