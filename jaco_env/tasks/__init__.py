"""Tasks: what the arm has to do with the objects on the table, and how it is judged
(:class:`Task`; an environment is a robot + scene + task + operator,
:class:`jaco_env.envs.jaco.JacoEnv`). A new task is one module here with a
:class:`Task` subclass; it works with every operator
(:mod:`jaco_env.operators`) and with the assistants, which read the observation."""

from jaco_env.tasks.base import Task
from jaco_env.tasks.drawer import DrawerTask
from jaco_env.tasks.drink import DrinkTask
from jaco_env.tasks.pickup import PickUpTask
from jaco_env.tasks.place import PlaceTask
from jaco_env.tasks.reach import ReachTask

__all__ = ["DrawerTask", "DrinkTask", "PickUpTask", "PlaceTask", "ReachTask", "Task"]
