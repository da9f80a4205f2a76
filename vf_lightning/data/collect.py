"""``python -m vf_lightning collect``: not implemented yet (issue "Unsupervised data collection")."""

import sys


def main(argv):
    print(
        "error: 'collect' is not implemented yet: it needs the tabletop environment and the "
        "samplers (issues 3 and 4).",
        file=sys.stderr,
    )
    return 2
