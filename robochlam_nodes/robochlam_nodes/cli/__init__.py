"""The robochlam command line."""
