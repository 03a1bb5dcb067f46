"""The floating-frame coefficients moved into the package (crank_slider/floating_frame.py);
this name stays for the prototype's scripts."""
from crank_slider.floating_frame import *  # noqa: F401,F403
from crank_slider.floating_frame import _taylor2, build  # noqa: F401
