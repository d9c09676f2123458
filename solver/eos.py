"""Tait equation of state (paper eq. 16, physics.md 3.2): p = B [(rho/rho0)^7 - 1], B = rho0 c0^2 / 7."""
import taichi as ti


@ti.func
def pressure(rho, rho0, B):
    """p = B [(rho/rho0)^7 - 1] (eq. 16); the 7th power as products."""
    s = rho / rho0
    s2 = s * s
    s4 = s2 * s2
    return B * (s4 * s2 * s - 1.0)


@ti.func
def density(p, rho0, B):
    """rho = rho0 (p/B + 1)^(1/7): eq. 16 inverted (Adami wall density, physics.md 3.6)."""
    return rho0 * ti.pow(p / B + 1.0, 1.0 / 7.0)


def internal_energy(rho, rho0, B):
    """Specific internal energy of the Tait fluid [J/kg], zero at rho0 (numpy; diagnostics and tests).

    e(rho) = int_rho0^rho p / rho'^2 drho' (first law, de = p/rho^2 drho, with eq. 16)
           = B [(rho/rho0)^6 / (6 rho0) + 1/rho - 7 / (6 rho0)].
    """
    s = rho / rho0
    return B * (s**6 / (6.0 * rho0) + 1.0 / rho - 7.0 / (6.0 * rho0))
