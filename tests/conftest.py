"""Suite-wide settings.

Under CI (the CI environment variable, as .ci/run has it) hypothesis runs derandomised: the same
examples every run, so a run's verdict depends on the code alone. Locally it explores new
examples each run, and keeps the ones that failed in its database to try first next time.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
