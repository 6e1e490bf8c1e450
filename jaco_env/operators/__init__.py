"""Operators: who commands the arm besides the policy, and who knows the goal
(:class:`Operator`): :class:`NoOperator` (the plain RL setting, one known target) and
:class:`JoystickOperator` (a simulated or real joystick user, a goal among
candidates). An environment is a robot + scene + task + operator
(:class:`jaco_env.envs.jaco.JacoEnv`)."""

from jaco_env.operators.base import NoOperator, Operator
from jaco_env.operators.joystick import JoystickOperator

__all__ = ["JoystickOperator", "NoOperator", "Operator"]
