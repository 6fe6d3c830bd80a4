"""training package."""

import training.registration  # noqa: F401  (registers FrontierSelection-v0)
