"""``auv campaign``: placeholder until its implementation lands."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Register nothing yet."""
