"""What a sweep's run ended as, in words: the outcome a sweep page and a certificate's slices show."""

from __future__ import annotations

__all__ = ["outcome_label"]


def outcome_label(row: dict) -> str:
    """What a run ended as: its mode sequence if it reached the goal, else its termination."""
    if row["termination"] == "goal_reached":
        return " → ".join(row["mode_sequence"])
    return row["termination"]
