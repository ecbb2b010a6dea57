"""The typed configuration lives in the bottom layer, :mod:`core.config`; this name is kept for scripts that
import ``emberswarm.config`` (it is the same module object, so patching either patches both)."""

import sys

from core import config as _config

sys.modules[__name__] = _config
