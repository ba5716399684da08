"""The strategies a plan can reorient the object with, and where its initial pose comes from:
names and the command lines' options (no imports: the executor's command line reads them at
start-up)."""

#: how a tuple reorients the object: `handover` (the holding arm picks and hands over, the
#: receiving arm regrasps and places: the method's), `direct` (one arm picks and places,
#: the grasp fixed on the object: Roles(arm, arm), no HO / RG) or `placement` (a composite:
#: one arm sets the object down in a stable intermediate pose, and an arm (the same or the
#: other) picks it up again and places it, or hands it over to the other for the place:
#: `stages`, a one-arm tuple and then a one-arm or a handover tuple)
STRATEGIES = ("handover", "direct", "placement")
#: what the scene mode can be asked for: a strategy, or `auto` (the cheapest feasible one)
SCENE_STRATEGIES = (*STRATEGIES, "auto")
#: the scene mode's strategy when none is named (PlanConfig.strategy None); the method's
#: modes and the baseline always hand over
SCENE_DEFAULT = "auto"
#: the command lines' help of --strategy (python -m planner, python -m executor sim)
STRATEGY_HELP = (
    "scene mode: auto (default: handover or direct, the shorter estimated cycle time; a "
    "placement where neither is feasible), handover (the method's sequence), direct (one arm "
    "picks and places), placement (set down in a stable pose and picked up again)"
)
#: motion profiles the command lines offer (planner.handoff.MotionConfig, .fast())
PROFILES = ("default", "fast")
#: where the object's initial pose comes from (PlanConfig.perception)
PERCEPTION = ("truth", "cameras")


def add_plan_options(parser) -> None:
    """--strategy, --perception, --profile and --depth-files, as `python -m planner` and
    `python -m executor sim` take them (an argparse parser or group)."""
    parser.add_argument("--strategy", default=None, choices=SCENE_STRATEGIES,
                        help=STRATEGY_HELP)  # fmt: skip
    parser.add_argument(
        "--perception",
        default="truth",
        choices=PERCEPTION,
        help="the object's initial pose for planning: truth (the task file) or cameras (the "
        "cell's depth cameras, segmented and registered); a simulated run executes the truth",
    )
    parser.add_argument(
        "--profile",
        default="default",
        choices=PROFILES,
        help="motion limits: default (the cell config's) or fast (UR's own MoveIt "
        "accelerations, 0.5 m/s tool moves, blended sequences: MotionConfig.fast, "
        "docs/motion.md)",
    )
    parser.add_argument(
        "--depth-files",
        default=None,
        metavar="DIR",
        help="perceive the object from recorded depth images (cameras.yaml and 16-bit PNGs, "
        "python -m twin.depth_files) instead of rendering the cameras; implies --perception "
        "cameras",
    )
