"""A simulated robot arm for cpmlang's trajectories: grasps, kinematics, planning, execution.

:func:`execute_trajectory` (``cpmlang execute``) takes a scene and a sampled trajectory of F and
runs it on a Franka Panda in PyBullet (:mod:`cpmlang.robot.execution`); grasps come from
:mod:`cpmlang.robot.grasps`, inverse kinematics and collision queries from
:mod:`cpmlang.robot.arm`, collision-free motions from :mod:`cpmlang.robot.planning` (OMPL).
"""

from cpmlang.robot.execution import OUTCOMES, Execution, execute_trajectory

__all__ = ["Execution", "execute_trajectory", "OUTCOMES", "ROBOTS"]

ROBOTS = ("panda",)  # the arms `--robot` names
