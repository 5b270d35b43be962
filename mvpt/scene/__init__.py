"""Scenes: built-in scenes made in code, and Mitsuba XML files."""
