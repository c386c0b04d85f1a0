"""``bipedopt sweep ARGS`` on the slow stand-in solver (:mod:`sweep_faults`): a fault test child."""

import sys

from sweep_faults import install_holds, slow_solver

from bipedopt.cli import main
from bipedopt.optimize.sweep import continuation

if __name__ == "__main__":
    continuation._default_solver = lambda: slow_solver
    install_holds()
    sys.exit(main(sys.argv[1:]))
