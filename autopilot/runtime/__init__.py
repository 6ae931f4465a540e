"""The one place that assembles a vehicle and runs it: the loop, the SIL / HIL / hardware backends, the scenario
runner. Only the runtime constructs a ``Vehicle``."""
