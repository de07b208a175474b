"""A control-law plugin whose entry point names a class that is not a ControlLaw."""


class Law:
    """Has a step(), but does not derive from fuzzy_fl_controller.core.laws.ControlLaw."""

    def step(self, x: float, x_dot: float) -> float:
        """Return no force at all (never called: the registry refuses the class)."""
        return 0.0
