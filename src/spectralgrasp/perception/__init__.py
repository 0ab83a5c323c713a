"""Perception: corrected Cube -> pixel probabilities -> objects -> suction points -> next pick.

Stages (one module each) pass the small frozen dataclasses of `perception.types`.
"""
