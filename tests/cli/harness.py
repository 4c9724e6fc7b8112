"""What the end-to-end scripts of tests/cli share: case registration and checks.

Each script runs as its own process, so CASES holds that script's cases only.
"""
CASES = {}


def case(fn):
    CASES[fn.__name__] = fn
    return fn


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)
