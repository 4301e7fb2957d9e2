"""User-facing errors: raised for bad input, printed by the CLI as one line without a traceback."""


class ComocavsError(Exception):
    """A mistake in user input (path, file content, parameter); the message names the value and what is allowed."""


class MapError(ComocavsError):
    """The CommonRoad map is missing, malformed, or does not contain the expected two-lane ring."""


class NetError(ComocavsError):
    """The SUMO network files are missing, malformed, or not the two-lane ring."""


class ConfigError(ComocavsError):
    """A scenario or training configuration value is missing, of the wrong type, or out of range."""


class SimulationError(ComocavsError):
    """The SUMO simulation cannot be started or driven as asked (e.g. a second simulation in one process)."""
