def spin_until_handled() -> None:
    """Runs bytecodes for a while: the interpreter calls a pending signal's handler between them."""
    for _ in range(10 ** 6):
        pass
