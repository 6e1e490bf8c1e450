"""Teleoperation: the reference policy and a person at the controls.

- :class:`TeleopPolicy`, the user's twist through damped least squares
  (``policies.teleop.TeleopPolicy``; it lives in :mod:`policies.core.dls`, below the
  learners that build on it, the residual agent);
- :mod:`.session`: the person-at-the-controls session, ``python -m policies.teleop``
  (:mod:`.__main__`, or ``jaco-teleop``);
- :mod:`.camera`: the viewer's default camera; :mod:`.overlay`: the overlay of mode,
  stick, goal, time, outcome and the assistant's alpha and belief; :mod:`.viewer`: the
  viewer with the session's keys; :mod:`.recorder`: the recorder of a person's episodes
  in the benchmark's and the imitation formats.
"""

from policies.core.dls import TeleopPolicy, scale_to_limits

__all__ = ["TeleopPolicy", "scale_to_limits"]
