"""The flightstack exception hierarchy: one root, specific leaves.

Outcomes of normal operation are values (enums); these exceptions are faults. The mission
executive is the one place that catches ``FlightstackError``, logs it and lands.
"""


class FlightstackError(Exception):
    """Root of every error raised by flightstack."""


class InvalidInput(FlightstackError, ValueError):
    """A value coming in from outside (a sensor, a packet, a file) is malformed."""


class ConfigError(FlightstackError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class PlanningError(FlightstackError):
    """The planner could not produce a path."""


class NoPathFound(PlanningError):
    """No collision-free path connects the start and the goal."""


class TransportError(FlightstackError):
    """A vehicle link failed."""


class LinkTimeout(TransportError):
    """A link did not answer within its timeout."""


class CommandRejected(TransportError):
    """The vehicle refused a command.

    Attributes:
        command: The command that was refused, e.g. ``"arm()"``.
        reason: The vehicle's reason, as it reported it (result code or STATUSTEXT).
    """

    def __init__(self, command: str, reason: str) -> None:
        super().__init__(f"{command} rejected: {reason}")
        self.command = command
        self.reason = reason


class PolicyError(FlightstackError):
    """The learned policy could not be loaded or run."""


class PolicySpecMismatch(PolicyError):
    """The model was trained for another observation spec than the runtime's."""
