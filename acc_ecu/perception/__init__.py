"""Perception: from sensor object lists to the one target the controller follows."""
