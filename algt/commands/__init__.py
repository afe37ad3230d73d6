"""The ``algt`` commands, one module each (:mod:`algt.cli` lists them); what several share is here."""


def add_plan_arguments(parser) -> None:
    """The data-plan options of the commands that generate the demo's data (``demo``, ``ablate``)."""
    parser.add_argument("--workers", type=int, default=2, help="processes for data generation (default 2)")
    parser.add_argument("--train-samples", type=int, default=None, help="override the plan's train split size")
    parser.add_argument("--eval-samples", type=int, default=None, help="override the plan's eval split size")
