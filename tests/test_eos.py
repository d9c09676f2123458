"""Tait equation of state (solver/eos.py): the internal energy of the energy tests (test_integrator.py,
test_energy.py)."""
import numpy as np

from solver.eos import internal_energy

RHO0, C0 = 1000.0, 16.9
B = RHO0 * C0**2 / 7.0


def test_internal_energy_is_zero_at_rest_density_and_its_derivative_is_p_over_rho_squared():
    assert internal_energy(RHO0, RHO0, B) == 0.0
    rho = np.linspace(990.0, 1020.0, 31)
    d = 1e-3
    de = (internal_energy(rho + d, RHO0, B) - internal_energy(rho - d, RHO0, B)) / (2 * d)
    p = B * ((rho / RHO0) ** 7 - 1.0)  # eq. 16
    np.testing.assert_allclose(de, p / rho**2, rtol=1e-6, atol=1e-9)


def test_internal_energy_is_the_acoustic_energy_for_a_small_compression():
    """e = c0^2 s^2 / 2 to first order in s = rho/rho0 - 1 (linear acoustics), and positive either way."""
    for s in (1e-3, -1e-3):
        e = internal_energy(RHO0 * (1 + s), RHO0, B)
        assert e > 0 and abs(e / (0.5 * C0**2 * s**2) - 1) < 0.01
