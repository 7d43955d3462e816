"""The run every model takes: read → start → filter → solution → score → write.

``types`` holds what passes between the stages, so that no stage imports another's module
to learn the shape of its input."""
