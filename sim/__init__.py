"""sim: plants, inverse-dynamics estimates, SDS controllers and the sampled closed loop.

The public surface of the package; the machinery lives in the underscore modules.

* Plants: :class:`Bioreactor` (Eq. 9) and :class:`Arm` (Section 3.2) over the pure dynamics
  of ``_bioreactor`` / ``_arm``; :data:`PLANTS`, :func:`make_plant`.
* Φ̂: the :class:`PhiHat` protocol, analytic :class:`BioreactorPhiHat`, :class:`ArmPhiHat`,
  the on-line adapting :class:`AdaptivePhiHat` (Corollary 2.5).
* Speed fields: :class:`LinearSpeedField`, :class:`ArmAccelerationField`,
  :class:`PDAccelerationField`.
* Controllers: :class:`GenericSDS`, :class:`FirstOrderSDS`, :class:`AnyOrderSDS`,
  :class:`ArmSDS`, :class:`ComputedTorque`, :class:`FeedForwardOnly`, :class:`ConstantControl`;
  :data:`CONTROLLERS`, :func:`make_controller`.
* Closed loop: :func:`simulate` → :class:`SimulationResult`; :class:`Sensor`,
  :class:`ArmReached`; batches :func:`run_batch`, :func:`parameter_grid`.
* Stability conditions: :func:`check_sign_properness` → :class:`SignPropernessResult`.
"""

from sim._adaptation import AdaptivePhiHat
from sim._analytic import ArmPhiHat, BioreactorPhiHat
from sim._arm import (
    ArmParams,
    arm_bias,
    arm_coriolis,
    arm_energy,
    arm_forward_dynamics,
    arm_forward_kinematics,
    arm_gravity,
    arm_inertia,
    arm_inverse_dynamics,
    arm_simplified_inverse_dynamics,
)
from sim._batch import parameter_grid, run_batch
from sim._bioreactor import (
    BioreactorParams,
    bioreactor_drift,
    bioreactor_equilibrium,
    bioreactor_equilibrium_control,
    bioreactor_input_matrix,
    bioreactor_inverse_dynamics,
    bioreactor_jacobian,
    bioreactor_rhs,
)
from sim._controllers import (
    CONTROLLERS,
    AnyOrderSDS,
    ArmSDS,
    ComputedTorque,
    ConstantControl,
    Controller,
    FeedForwardOnly,
    FirstOrderSDS,
    GenericSDS,
    make_controller,
)
from sim._loop import INTEGRATORS, ArmReached, simulate
from sim._plants import PLANTS, Arm, Bioreactor, Plant, make_plant
from sim._protocol import PhiHat
from sim._result import SimulationResult
from sim._sensors import SENSORS, Sensor, make_sensor
from sim._speed_fields import ArmAccelerationField, LinearSpeedField, PDAccelerationField
from sim._stability import SignPropernessResult, check_sign_properness

__all__ = [
    "CONTROLLERS",
    "INTEGRATORS",
    "PLANTS",
    "SENSORS",
    "AdaptivePhiHat",
    "AnyOrderSDS",
    "Arm",
    "ArmAccelerationField",
    "ArmParams",
    "ArmPhiHat",
    "ArmReached",
    "ArmSDS",
    "Bioreactor",
    "BioreactorParams",
    "BioreactorPhiHat",
    "ComputedTorque",
    "ConstantControl",
    "Controller",
    "FeedForwardOnly",
    "FirstOrderSDS",
    "GenericSDS",
    "LinearSpeedField",
    "PDAccelerationField",
    "PhiHat",
    "Plant",
    "Sensor",
    "SignPropernessResult",
    "SimulationResult",
    "arm_bias",
    "arm_coriolis",
    "arm_energy",
    "arm_forward_dynamics",
    "arm_forward_kinematics",
    "arm_gravity",
    "arm_inertia",
    "arm_inverse_dynamics",
    "arm_simplified_inverse_dynamics",
    "bioreactor_drift",
    "bioreactor_equilibrium",
    "bioreactor_equilibrium_control",
    "bioreactor_input_matrix",
    "bioreactor_inverse_dynamics",
    "bioreactor_jacobian",
    "bioreactor_rhs",
    "check_sign_properness",
    "make_controller",
    "make_plant",
    "make_sensor",
    "parameter_grid",
    "run_batch",
    "simulate",
]
