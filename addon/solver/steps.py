"""Work split into steps: generators that yield between short pieces of work, so a caller (the
live preview) can spread it over slices of time. No Blender."""


def drain(steps):
    """Run a step generator to its end, ignoring what it yields; returns its value."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def stages(steps, fraction, stage):
    """Run a step generator of bare yields, yielding (fraction, stage) at each; returns its value."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value
        yield fraction, stage
