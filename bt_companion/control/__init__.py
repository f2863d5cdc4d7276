"""Control: MPPI with a Control Barrier Function, the motion model and the local costmap.

``MPPICBF`` (mppi.py) is the controller; ``MotionLimits`` and the closed-form rollout live
in motion.py, ``LocalCostmap`` in costmap.py, the per-person barrier and the shield on the
sent command in cbf.py, the opt-in ``torch.compile`` form of the batch in fused.py, and a
kinematic closed loop for tests and benchmarks in closed_loop.py. Nothing here imports
py_trees or rclpy; the skill ``TrackWithMPPICBF`` wraps it for the tree.

Submodules are imported explicitly (``from bt_companion.control.mppi import MPPICBF``) so that
using the costmap alone does not import torch.
"""
