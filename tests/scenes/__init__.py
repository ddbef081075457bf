"""Scene tests: every example renders; effects change exactly their part of the kernel."""
