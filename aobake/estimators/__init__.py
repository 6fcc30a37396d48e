"""AO estimators: calcAO through a field, the ray-traced reference; ``base`` says what one is."""
