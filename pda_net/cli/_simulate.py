"""``pda-net simulate``: one closed loop from the command line, trajectory to a file.

Examples::

    # the bioreactor under first-order SDS with a wrong model (γ̂ = 1.1 γ)
    pda-net simulate --plant bioreactor --controller sds --model-param gamma=0.528 \\
        --target 0.1737 0.7978 --duration 50 --output run.npz
    # the perturbed arm under SDS with the nominal model, slow sampling
    pda-net simulate --plant arm --preset perturbed --controller arm-sds \\
        --control-period 0.05 --output run.json
    # open loop at a constant control
    pda-net simulate --plant bioreactor --controller none --control 1.0652 0.0004 \\
        --duration 200 --initial 0.1738 0.7979

Plants and their defaults (those of Section 3 of the paper):

* ``bioreactor``: state ``c = (c1, c2)``; ``--initial 0.1237 0.8760``, ``--target 0.1287
  0.8688``, ``--duration 50``, ``--control-period 0.5``, speed field ``v = λ (c* − c)`` with
  ``--speed-gain`` λ = 0.3, ``--feedback-gain`` Λ = 1. Controllers: ``sds`` (first-order SDS,
  Eq. 7), ``any-order-sds`` (Thm 2.4, λf = 1), ``feedforward`` (``u = Φ̂(c, v)``), ``none``.
* ``arm``: state ``(θ, θ̇)``; ``--initial`` takes 3 angles (θ̇ = 0) or 6 numbers;
  ``--initial 0.0332 0.0125 1.0529``, ``--target 0.1044 1.1156 0.6828``, ``--duration 20``,
  ``--control-period 0.01``; ``--preset nominal|perturbed``. Controllers: ``sds``/``arm-sds``
  (``u = λf M̂(a − θ̈) + w``, ``a = kv (λp (θd − θ) − θ̇)``), ``any-order-sds`` (the same with
  λf = 1), ``computed-torque`` (``u = λf Ψ̂0(θ, kp (θd − θ) − kv θ̇)``, ``--speed-gain`` is
  kp), ``feedforward`` (``u = Ψ̂0(θ, a)``), ``none``. Gains default to the project gains of
  ``pda-net reproduce arm`` (:data:`sim.experiments.GAINS`).

``--param NAME=VALUE`` changes the plant (after ``--preset``), ``--model-param NAME=VALUE``
the controller's model Φ̂ (which otherwise is the nominal plant); both may repeat. ``--control``
is the constant control of ``--controller none`` (default zero).

``--output FILE`` (``.npz`` or ``.json``) receives ``t``, ``state``, ``control``,
``integrator``, ``tracking_error``, ``status``, ``message``, ``n_steps``, ``t_final`` (see
:class:`sim.SimulationResult`). Exit code 0 for a run that completed or met its stop
condition, 1 for a diverged run (its trajectory up to the divergence is still written), 2 for
bad input.
"""

from __future__ import annotations

import dataclasses
import math
import sys

CONTROLLER_CHOICES = ("sds", "any-order-sds", "arm-sds", "computed-torque", "feedforward",
                      "none")

_DEFAULTS = {
    "bioreactor": {"initial": (0.1237, 0.8760), "target": (0.1287, 0.8688), "duration": 50.0,
                   "control_period": 0.5},
    "arm": {"initial": (0.0332, 0.0125, 1.0529), "target": (0.1044, 1.1156, 0.6828),
            "duration": 20.0, "control_period": 0.01},
}


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE

    parser.add_argument("--plant", choices=("bioreactor", "arm"), required=True)
    parser.add_argument("--preset", choices=("nominal", "perturbed"),
                        help="arm parameters (default nominal); not for the bioreactor")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a plant parameter (repeatable), e.g. M2=20 or gamma=0.5")
    parser.add_argument("--model-param", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter of the controller's model (repeatable)")
    parser.add_argument("--controller", choices=CONTROLLER_CHOICES, default="sds")
    parser.add_argument("--speed-gain", type=float, metavar="GAIN",
                        help="λ of v = λ(c* − c) (bioreactor), λp (arm SDS), kp (computed "
                             "torque)")
    parser.add_argument("--velocity-gain", type=float, metavar="KV",
                        help="kv of the arm's acceleration field")
    parser.add_argument("--feedforward-gain", type=float, metavar="LAMBDA_F", help="λf")
    parser.add_argument("--feedback-gain", type=float, metavar="LAMBDA", help="Λ")
    parser.add_argument("--control", type=float, nargs="+", metavar="U",
                        help="constant control of --controller none")
    parser.add_argument("--initial", type=float, nargs="+", metavar="X",
                        help="initial state (arm: 3 angles or 6 numbers)")
    parser.add_argument("--target", type=float, nargs="+", metavar="X", help="set point")
    parser.add_argument("--duration", type=float, help="simulated time in s")
    parser.add_argument("--step", type=float, default=0.01, help="integration step (0.01)")
    parser.add_argument("--control-period", type=float,
                        help="zero-order hold, a multiple of --step")
    parser.add_argument("--integrator", choices=("euler", "rk4"), default="euler")
    parser.add_argument("--sensor", choices=("exact", "finite_difference"),
                        default="finite_difference",
                        help="how ċ / θ̈ is measured (default finite_difference)")
    parser.add_argument("--noise-std", type=float, default=0.0,
                        help="std of Gaussian sensor noise (needs --seed)")
    parser.add_argument("--seed", type=int, help="seed of the sensor noise")
    parser.add_argument("--stop-tolerance", type=float,
                        help="arm: stop when Σ|θ − θd| + Σ|θ̇| < this (e.g. 0.05)")
    parser.add_argument("--record-every", type=int, default=1, help="record every N steps")
    parser.add_argument("--output", metavar="FILE",
                        help=f"write the trajectory (.npz or .json; {FILE_RULE})")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def _parse_assignments(items, option, params):
    """``["NAME=VALUE", ...]`` → a copy of ``params`` with those fields replaced."""
    names = [f.name for f in dataclasses.fields(params)]
    changes = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"{option} must look like NAME=VALUE, got {item!r}")
        if name not in names:
            raise ValueError(f"{option}: unknown parameter {name!r}; known: {names}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"{option} {name}: {value!r} is not a number") from None
        if not math.isfinite(number):
            raise ValueError(f"{option} {name} must be finite, got {value!r}")
        changes[name] = number
    if not changes:
        return params
    try:
        return dataclasses.replace(params, **changes)
    except ValueError as exc:  # the parameters' own range checks
        raise ValueError(f"{option}: {exc}") from exc


def _vector(values, option, sizes):
    if values is None:
        return None
    if len(values) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise ValueError(f"{option} takes {want} numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{option} must be finite, got {values}")
    return list(values)


def _positive(value, option):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{option} must be finite and > 0, got {value}")
    return value


def _check_control_period(control_period, step, defaulted, plant_name):
    """sim.simulate's rule (a whole multiple of the step, to a relative 1e-9), named for the
    command line's options."""
    from sim._checks import whole_substeps

    if whole_substeps(control_period, step) is None:
        ratio = control_period / step
        given = (f"the {plant_name}'s default --control-period {control_period:g}" if defaulted
                 else f"--control-period {control_period:g}")
        raise ValueError(f"{given} must be a whole multiple of --step {step:g} (their ratio is "
                         f"{ratio:.12g})")


def build(args):
    """Validate the arguments; return ``(plant, controller, initial_state, kwargs)``."""
    import numpy as np

    import sim
    from pda_net.cli._paths import check_output_file
    from sim.experiments import GAINS

    plant_name = args.plant
    defaults = _DEFAULTS[plant_name]
    for option in ("speed_gain", "velocity_gain", "feedforward_gain", "feedback_gain",
                   "duration", "step", "control_period", "stop_tolerance"):
        _positive(getattr(args, option), "--" + option.replace("_", "-"))
    if not (math.isfinite(args.noise_std) and args.noise_std >= 0):
        raise ValueError(f"--noise-std must be finite and >= 0, got {args.noise_std}")
    if args.record_every < 1:
        raise ValueError(f"--record-every must be >= 1, got {args.record_every}")

    if plant_name == "bioreactor":
        if args.preset is not None:
            raise ValueError("--preset is for the arm only")
        base = sim.BioreactorParams()
        plant_params = _parse_assignments(args.param, "--param", base)
        model_params = _parse_assignments(args.model_param, "--model-param", base)
        plant = sim.Bioreactor(plant_params)
        phi_hat = sim.BioreactorPhiHat(model_params)
        n = 2
        initial = _vector(args.initial, "--initial", (2,)) or list(defaults["initial"])
    else:
        base = sim.ArmParams.perturbed() if args.preset == "perturbed" else sim.ArmParams()
        plant_params = _parse_assignments(args.param, "--param", base)
        model_params = _parse_assignments(args.model_param, "--model-param",
                                          sim.ArmParams.nominal())
        plant = sim.Arm(plant_params)
        phi_hat = sim.ArmPhiHat(model_params)
        n = 3
        initial = _vector(args.initial, "--initial", (3, 6)) or list(defaults["initial"])
        if len(initial) == 3:
            initial = initial + [0.0, 0.0, 0.0]
    target = np.array(_vector(args.target, "--target", (n,)) or defaults["target"])
    if plant_name == "bioreactor" and args.controller != "none":
        # the set point must lie where the model is invertible (det B = -S c1): the same
        # domain check as for the initial state
        try:
            phi_hat.A_hat(target)
        except ValueError as exc:
            raise ValueError(f"--target {target.tolist()} is outside the model's domain: "
                             f"{exc}") from exc

    controller_name = args.controller
    if controller_name != "none" and args.control is not None:
        raise ValueError("--control is the constant control of --controller none")
    gains_given = {name: getattr(args, name) for name in
                   ("speed_gain", "velocity_gain", "feedforward_gain", "feedback_gain")
                   if getattr(args, name) is not None}

    def refuse(*names):
        for name in names:
            if name in gains_given:
                raise ValueError(f"--{name.replace('_', '-')} has no meaning for "
                                 f"--controller {controller_name} on the {plant_name}")

    if controller_name == "none":
        refuse("speed_gain", "velocity_gain", "feedforward_gain", "feedback_gain")
        control = _vector(args.control, "--control", (plant.control_dim,))
        controller = sim.ConstantControl(control if control is not None
                                         else [0.0] * plant.control_dim)
    elif plant_name == "bioreactor":
        refuse("velocity_gain")
        if controller_name in ("arm-sds", "computed-torque"):
            raise ValueError(f"--controller {controller_name} is for the arm only")
        field = sim.LinearSpeedField(target, gains_given.get("speed_gain", 0.3))
        if controller_name == "sds":
            refuse("feedforward_gain")
            controller = sim.FirstOrderSDS(phi_hat, field, gains_given.get("feedback_gain", 1.0))
        elif controller_name == "any-order-sds":
            refuse("feedforward_gain")
            controller = sim.AnyOrderSDS(phi_hat, field, gains_given.get("feedback_gain", 1.0))
        else:  # feedforward
            refuse("feedforward_gain", "feedback_gain")
            controller = sim.FeedForwardOnly(phi_hat, field)
    else:
        sds = GAINS["project"]["sds"]
        position = gains_given.get("speed_gain", sds["position_gain"])
        velocity = gains_given.get("velocity_gain", sds["velocity_gain"])
        if controller_name in ("sds", "arm-sds"):
            controller = sim.ArmSDS(
                phi_hat, target, position_gain=position, velocity_gain=velocity,
                feedforward_gain=gains_given.get("feedforward_gain", sds["feedforward_gain"]),
                feedback_gain=gains_given.get("feedback_gain", sds["feedback_gain"]))
        elif controller_name == "any-order-sds":
            refuse("feedforward_gain")
            field = sim.ArmAccelerationField(sim.LinearSpeedField(target, position), velocity)
            controller = sim.AnyOrderSDS(phi_hat, field,
                                         gains_given.get("feedback_gain", sds["feedback_gain"]))
        elif controller_name == "computed-torque":
            refuse("feedback_gain")
            ct = GAINS["project"]["computed_torque"]
            controller = sim.ComputedTorque(
                phi_hat, target, position_gain=gains_given.get("speed_gain", ct["position_gain"]),
                velocity_gain=gains_given.get("velocity_gain", ct["velocity_gain"]),
                feedforward_gain=gains_given.get("feedforward_gain", ct["feedforward_gain"]))
        else:  # feedforward
            refuse("feedforward_gain", "feedback_gain")
            field = sim.ArmAccelerationField(sim.LinearSpeedField(target, position), velocity)
            controller = sim.FeedForwardOnly(phi_hat, field)

    if args.noise_std > 0:
        if args.seed is None:
            raise ValueError("--noise-std needs --seed (runs are reproducible)")
        sensor = sim.Sensor(args.sensor, args.noise_std, np.random.default_rng(args.seed))
    else:
        sensor = args.sensor
    stop = None
    if args.stop_tolerance is not None:
        if plant_name != "arm":
            raise ValueError("--stop-tolerance is for the arm only")
        stop = sim.ArmReached(target, args.stop_tolerance)
    if args.output is not None:
        if not args.output.endswith((".npz", ".json")):
            raise ValueError(f"--output must end in .npz or .json, got {args.output!r}")
        check_output_file(args.output, "--output")
    control_period = (args.control_period if args.control_period is not None
                      else max(defaults["control_period"], args.step))
    _check_control_period(control_period, args.step, args.control_period is None, plant_name)
    kwargs = {
        "duration": args.duration if args.duration is not None else defaults["duration"],
        "step": args.step,
        "control_period": control_period,
        "integrator": args.integrator,
        "sensor": sensor,
        "stop": stop,
        "record_every": args.record_every,
    }
    return plant, controller, initial, kwargs


def run(args) -> int:
    import numpy as np

    import sim

    plant, controller, initial, kwargs = build(args)
    duration = kwargs.pop("duration")
    result = sim.simulate(plant, controller, initial, duration, **kwargs)
    if args.output:
        result.save(args.output)
    if not args.quiet or result.status == "diverged":
        with np.printoptions(precision=6, suppress=False):
            # the message names the status itself in most cases ("completed 2000 steps")
            outcome = (result.message if result.status in result.message
                       else f"{result.status} ({result.message})")
            print(f"{args.plant} / {args.controller}: {outcome}; "
                  f"t_final = {result.t_final:g} s", file=sys.stdout)
            print(f"  final state   {result.state[-1]}", file=sys.stdout)
            print(f"  final control {result.control[-1]}", file=sys.stdout)
            if args.output:
                print(f"  wrote {args.output}", file=sys.stdout)
    return 1 if result.status == "diverged" else 0
