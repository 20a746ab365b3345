"""Gymnasium environments: :class:`NavigateEnv` (``hamnav/Navigate-v0``)."""

from __future__ import annotations

from .navigate import NavigateEnv

__all__ = ["NavigateEnv"]
