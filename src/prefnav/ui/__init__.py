"""The web page a person answers queries in (`prefnav serve`)."""

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})  # host names that reach only this machine
