"""Readers of icemap's inputs: video files and image folders, navigation logs, masks."""
