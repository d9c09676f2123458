"""What the pair passes share (simulation.py, lanes.py): the compile-time options of the force pass and
the slots of the reductions they write into the numpy array `stats`."""

# bits of the force pass's compile-time `one_pass` option: the Verlet pass (physics.md 3.7) and which of
# its extra terms it sums; WITH_SPS: the SPS stress is on (the lane pass compiles it in or out, the pass
# over particles tests use_sps at run time)
ONE_PASS, WITH_GRAD, WITH_XSPH, WITH_DELTA, WITH_SPS = 1, 2, 4, 8, 16
# slots of the reduction vector `stats`
A_MAX, V_MAX, NU_MAX, RHO_ERR, CHECKSUM, N_OUT, N_STATS = 0, 1, 2, 3, 4, 5, 8
