"""``python -m vf_lightning evaluate``: not implemented yet (issue "Visual MPC")."""

import sys


def main(argv):
    print(
        "error: 'evaluate' is not implemented yet: it needs the environment, a trained "
        "predictor and the planner (issues 3, 5 and 7).",
        file=sys.stderr,
    )
    return 2
