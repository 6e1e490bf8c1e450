"""A person at the controls: the viewer's default camera (:mod:`.camera`), the overlay
of mode, stick, goal, time, outcome and the assistant's alpha and belief
(:mod:`.overlay`), the viewer with the session's keys (:mod:`.viewer`), and the
recorder of a person's episodes in the benchmark's and the imitation formats
(:mod:`.recorder`). The entry point is ``python -m policies.teleop``."""
