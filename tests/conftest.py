"""Suite-wide settings. Hypothesis never fails a test on wall-clock time: its default deadline
(200 ms an example) would make a result depend on the machine's speed and load."""
from hypothesis import settings

settings.register_profile("vdsl", deadline=None)
settings.load_profile("vdsl")
