"""The ``robot:`` section against the rest of the file and against the rig.

A robot campaign must agree with its port: a ``sim://`` port is the robot exactly when its
URL says ``robot=static|free`` (and then the same configuration, with the simulated robot's
three tentacles); so is a ``simavr://`` port, whose ``robot=`` runs the firmware's robot
build (three servos, the position channel) and without it the tank's firmware (one servo). A
real rig says what it is in IDENTIFY: as many servos as ``robot.tentacles`` and, to swim
free, the position channel (checked by ``tentacle check --rig`` and by ``run`` when it opens
the rig). ``swim_speed`` is asked only of a free robot, whose rig streams its position.
"""

from __future__ import annotations

from typing import Any

from orchestrator.config.campaign import CampaignConfig

Problem = tuple[tuple[str | int, ...], str]
SIM_ROBOT_TENTACLES = 3  # drivers.sim.robot.RobotParams.tentacles (no physics imported here)


def robot_checks(config: CampaignConfig) -> list[Problem]:
    """What disagrees between the robot section, the port, the objective and the protocol."""
    return [*_port(config), *_offset(config), *_swim_speed(config)]


def _robot_of_port(port: str) -> tuple[bool, str | None]:
    """(the port is a simulation, the robot configuration its URL says: None for the tank)."""
    if port.startswith("simavr://"):
        from drivers.sim.protocol_simavr import robot_of_simavr_url

        return True, robot_of_simavr_url(port)
    if port.startswith("sim://"):
        from drivers.sim.protocol_sim import robot_of_sim_url

        return True, robot_of_sim_url(port)
    return False, None


def _port(config: CampaignConfig) -> list[Problem]:
    robot, port = config.robot, config.rig.port
    simulated, on_port = _robot_of_port(port)
    if not simulated:
        return []
    if port.startswith("simavr://") and robot is not None and on_port is None:
        return [
            (
                ("robot", "configuration"),
                f"robot.configuration is {robot.configuration}, but rig.port {port} is the "
                "tank's firmware (one servo, no position channel): add "
                f"robot={robot.configuration} to the URL for the firmware's robot build",
            )
        ]
    if robot is None:
        if on_port is None:
            return []
        return [
            (
                ("rig", "port"),
                f"rig.port {port} is the robot ({on_port}) but the file has no robot: section "
                f"(add robot: {{configuration: {on_port}}})",
            )
        ]
    if on_port is None:
        return [
            (
                ("robot", "configuration"),
                f"robot.configuration is {robot.configuration}, but rig.port {port} is the "
                f"tank (add robot={robot.configuration} to the URL)",
            )
        ]
    errors: list[Problem] = []
    if on_port != robot.configuration:
        errors.append(
            (
                ("robot", "configuration"),
                f"robot.configuration is {robot.configuration}, but rig.port {port} says "
                f"robot={on_port}",
            )
        )
    if robot.tentacles != SIM_ROBOT_TENTACLES:
        errors.append(
            (
                ("robot", "tentacles"),
                f"{robot.tentacles} tentacles, but the simulated robot has {SIM_ROBOT_TENTACLES}",
            )
        )
    return errors


def _offset(config: CampaignConfig) -> list[Problem]:
    robot = config.robot
    if robot is None:
        return []
    errors: list[Problem] = []
    if "offset_deg" in config.protocol.model_fields_set and config.protocol.offset_deg != 0:
        errors.append(
            (
                ("protocol", "offset_deg"),
                "a robot campaign's offset is the controller's (robot.offset_fraction of the "
                "amplitude): leave protocol.offset_deg out",
            )
        )
    limits = config.rig.limits
    a_hi = config.amplitude_bounds_deg[1]
    offset = robot.offset_deg(a_hi)
    if offset > limits.max_offset_deg:
        errors.append(
            (
                ("robot", "offset_fraction"),
                f"the offset at {a_hi:g} deg is {offset:g} deg, above "
                f"rig.limits.max_offset_deg = {limits.max_offset_deg:g} deg",
            )
        )
    if a_hi + offset > 90:
        errors.append(
            (("robot", "offset_fraction"), f"offset plus amplitude at {a_hi:g} deg exceeds 90 deg")
        )
    return errors


def _asks_swim_speed(config: CampaignConfig) -> bool:
    names: set[str] = {config.objective.metric}
    names |= {o.metric for o in config.objectives or []}
    names |= {c.metric for c in config.constraints or []}
    return "swim_speed" in names


def _swim_speed(config: CampaignConfig) -> list[Problem]:
    if not _asks_swim_speed(config):
        return []
    robot = config.robot
    if robot is None or robot.configuration != "free":
        what = "no robot: section" if robot is None else "robot.configuration: static"
        return [
            (
                ("objective", "metric"),
                f"swim_speed needs the free robot and its position channel, but the file has "
                f"{what} (robot: {{configuration: free}} on a rig that streams its position)",
            )
        ]
    # estimators.swim brings scipy.signal (1.4 s): only a swim_speed campaign pays for it.
    from estimators.swim import MIN_STEADY_CYCLES, steady_start_cycle

    p, f_hi = config.protocol, config.frequency_bounds_hz[1]
    first = steady_start_cycle(f_hi, p.warmup_cycles, robot.accelerate_s)
    steady = p.warmup_cycles + p.measured_cycles - first
    if steady < MIN_STEADY_CYCLES:
        return [
            (
                ("protocol", "measured_cycles"),
                f"at {f_hi:g} Hz only {max(steady, 0)} of the {p.measured_cycles} measured cycles "
                f"begin {robot.accelerate_s:g} s after the start (robot.accelerate_s); the "
                f"swimming speed needs {MIN_STEADY_CYCLES}: at least "
                f"{first + MIN_STEADY_CYCLES - p.warmup_cycles} measured cycles",
            )
        ]
    return []


def identity_problem(config: CampaignConfig, identity: Any) -> str | None:
    """What the rig's IDENTIFY says against the robot section (None: they agree)."""
    from drivers.protocol import Capability

    servos = int(getattr(identity, "servos", 1))
    caps = int(getattr(identity, "capabilities", 0))
    robot = config.robot
    if robot is None:
        if servos > 1:
            return f"the rig drives {servos} servos (a robot), but the file has no robot: section"
        return None
    if servos != robot.tentacles:
        return f"robot.tentacles is {robot.tentacles}, but the rig drives {servos} servo(s)"
    if robot.configuration == "free" and not caps & int(Capability.POSITION):
        return (
            "robot.configuration is free, but the rig has no position channel (IDENTIFY's "
            "capabilities): its swimming speed cannot be measured"
        )
    return None
