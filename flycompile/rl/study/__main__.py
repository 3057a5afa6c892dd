"""``python -m flycompile.rl.study``: the study's command line (:mod:`flycompile.rl.study.cli`)."""

import sys

from flycompile.rl.study.cli import main

sys.exit(main())
