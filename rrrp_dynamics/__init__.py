"""
Online inverse dynamics of the 6-RR-RP-RR parallel manipulator.

The package's public core API; imports ``dynamics``, ``errors``, ``forward_kinematics`` and
``model`` only (so that every entry kernel is defined when the package is; importing
the package loads no ROS, bag or command-line module).

The core (everything but ``node``, ``cli`` and the tools) needs numpy, scipy, pyyaml and
numba only (its compiled kernels: ``rrrp-dynamics compile``, or the first use, compiles them)::

    from rrrp_dynamics import InverseDynamics
    dynamics = InverseDynamics()                     # the paper's model, exact formulation
    result = dynamics.solve(position, quaternion_xyzw, twist, accel, wrench_on_platform)
    result.actuator_forces                           # f_4jz of legs 1..6 (N)
"""
from .dynamics import DynamicsResult, InverseDynamics
from .errors import InputError, KinematicsError, ModelError, RrrpError, SetpointError, SolverError
from .forward_kinematics import ForwardKinematics, ForwardKinematicsError
from .model import default_model, load_model, Model

__all__ = ['DynamicsResult', 'ForwardKinematics', 'ForwardKinematicsError', 'InverseDynamics',
           'InputError', 'KinematicsError', 'Model',
           'ModelError', 'RrrpError', 'SetpointError', 'SolverError', 'default_model',
           'load_model']
