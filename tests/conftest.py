"""Fixtures shared by the tests."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import pytest


@pytest.fixture
def refused(capsys: pytest.CaptureFixture[str]) -> Callable[..., str]:
    """``refused(main, argv, *fragments)``: ``main(argv)`` exits with status 2 and one line on
    stderr, no traceback, holding every fragment; returns the line."""
    def check(main: Callable[[Sequence[str]], Any], argv: Sequence[str], *fragments: str) -> str:
        capsys.readouterr()
        with pytest.raises(SystemExit) as stopped:
            main(list(argv))
        assert stopped.value.code == 2, stopped.value.code
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "Traceback" not in err, err
        for fragment in fragments:
            assert fragment in err, (fragment, err)
        return err
    return check
