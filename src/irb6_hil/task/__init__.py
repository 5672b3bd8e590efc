"""The contact task: approach, settle, slide, retract."""
