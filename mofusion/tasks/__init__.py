"""Tasks: in-painting post-processors and in-betweening, driving the samplers through masks and hooks."""
