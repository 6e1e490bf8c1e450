"""What every policy shares: the observation parser (:mod:`.observation`), the pose
references of the controllers (:mod:`.references`: the goal-free hold pose, the
pre-grasp approach funnel), the joint-space homing (:mod:`.homing`) and the damped
least squares of the reference teleoperation (:mod:`.dls`, ``TeleopPolicy``). Imports
nothing else of :mod:`policies`, so every other part may build on it."""
