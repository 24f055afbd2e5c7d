"""Geometry: rotations (see the glossary in :mod:`mofusion.geometry.rotations`)."""

from mofusion.geometry.rotations import *  # noqa: F401,F403
from mofusion.geometry.rotations import EULER_ORDERS  # noqa: F401
