"""Suite-wide settings. Hypothesis never fails a test on wall-clock time: its default deadline
(200 ms an example) would make a result depend on the machine's speed and load. The suite's
examples are derandomised (the same on every run and every clean clone, so CI's verdict is
the code's, not the draw's); VDSL_HYPOTHESIS=explore draws fresh ones, which is how bugs are
hunted (docs/stability.md lists what such runs found)."""
import os

from hypothesis import settings

settings.register_profile("vdsl", deadline=None, derandomize=True)
settings.register_profile("explore", deadline=None)   # fresh random examples every run
settings.load_profile(os.environ.get("VDSL_HYPOTHESIS", "vdsl"))
