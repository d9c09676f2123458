"""Typed errors raised by the solver."""


class ConfigError(ValueError):
    """A parameter or scene value outside what the solver accepts.

    The message names the key, the value and what is allowed, on one line.
    """

    def __init__(self, key: str, value, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


class DivergenceError(RuntimeError):
    """The simulation left its bounds during a step.

    The state before the failing step is still in the Simulation.
    """

    def __init__(self, t: float, step: int, quantity: str, value, hint: str = ""):
        self.t, self.step, self.quantity, self.value, self.hint = t, step, quantity, value, hint
        msg = f"diverged at t = {t:.6g} s (step {step}): {quantity} = {value}"
        if hint:
            msg += f"; {hint}"
        super().__init__(msg)
