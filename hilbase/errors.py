"""One exception type for anything the user can fix (bad file, bad option, bus down)."""


class UserError(Exception):
    """A problem in the user's input or set-up.

    The message is one line that says what is wrong and how to fix it; the CLIs
    print it without a traceback and exit non-zero.
    """


class Lost(UserError):
    """A peer that was there went away mid-work (the ECU stopped answering, the bus closed): the command did
    what it could and failed, so it exits 1, not 2."""

    exit_status = 1
