"""A scenario's margins along its command, before any run: how close the command comes to
the stroke, the joints' angle limits, the leg-leg clearance, a singularity and the
cylinders' force limit (docs/workspace.md, "Along a command"). ``stewart-drake validate``
prints them; a run stores them in ``summary.json`` (``command_margins``)."""

from stewart_drake.digital.commands import command_margins, trajectory

#: What the margins assume, stored with them.
ASSUMPTIONS = (
    "the scenario's nominal geometry (its stroke, joints' angle limits, capsules and force "
    "limit: docs/workspace.md)",
    "forces: the plate alone (Table 1's mass and inertia, Eq. 1's nominal model) plus the "
    "plant's Coulomb and viscous friction when it is on; the legs' weight and inertia and any "
    "payload are left out",
    "sampled at the command's 3 ms (more coarsely for very long commands: step_s)",
)


def scenario_margins(scenario) -> dict:
    """The margins of ``scenario``'s command over its duration (mm, deg, N; the time of
    each), with the assumptions they rest on."""
    friction = scenario.plant.friction
    report = command_margins(
        scenario.geometry,
        trajectory(scenario.command, scenario.geometry),
        scenario.duration,
        coulomb=friction.coulomb if friction.enabled else None,
        viscous=friction.viscous if friction.enabled else None,
    )
    return {**report, "assumptions": list(ASSUMPTIONS)}


def margins_table(report: dict) -> str:
    """The margins as a few lines of text (the output of ``stewart-drake validate``)."""
    stroke = report["stroke_margin_mm"]
    joints = report["joint_angle_margin"]
    worst_joint = min(("universal", "spherical"), key=lambda k: joints[k]["margin_deg"])
    joint = joints[worst_joint]
    force = report["force_headroom_n"]
    cond = report["max_condition_number"]
    clearance = report["leg_clearance_mm"]
    legs = " ".join(f"{v:6.1f}" for v in stroke["per_leg"])
    return "\n".join(
        [
            f"command margins (every {1e3 * report['step_s']:g} ms over "
            f"{report['samples']} samples; docs/workspace.md):",
            f"  stroke margin per leg (mm): {legs}  (least {stroke['least']:.1f})",
            f"  joint-angle margin: {joint['margin_deg']:.2f} deg "
            f"({worst_joint} joint of leg {joint['leg']}, t = {joint['time_s']:.3f} s)",
            f"  force headroom: {force['least']:.0f} N of "
            f"{report['limits']['force_limit_n']:g} N (leg {force['leg']}, "
            f"t = {force['time_s']:.3f} s)",
            f"  largest cond(J): {cond['value']:.2f} (t = {cond['time_s']:.3f} s)",
            f"  least leg clearance: {clearance['least']:.1f} mm "
            f"(t = {clearance['time_s']:.3f} s)",
        ]
    )
