"""Stand-ins the design tests share (no Dask cluster in the suite)."""


class LazyFuture:
    """A stand-in Dask future whose task runs when it is first polled (``done``) or read (``result``)."""

    def __init__(self, fn, args):
        self.fn, self.args, self.ran = fn, args, False

    def done(self):
        if not self.ran:
            self.value, self.ran = self.fn(*self.args), True
        return True

    def result(self):
        self.done()
        return self.value
