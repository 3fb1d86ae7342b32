"""The stack's own error type: a genuine numerical failure of the controller.

The env ends an episode with ``termination="controller_error"`` only for this exception (or a
subclass); any other exception — a shape bug, a user's hook raising — propagates to the caller,
so a defect is never mistaken for a controller that lost the robot.
"""

from __future__ import annotations


class ControllerError(RuntimeError):
    """A numerical failure of the control stack (non-finite state, solver breakdown, singular model)."""
