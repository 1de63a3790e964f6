"""tracker.errors.InputError: one line naming the file, the field and what is allowed, also when it
is raised in a worker process."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import pytest

from tracker.errors import InputError


def _raise(source: str) -> None:
    raise InputError(source, "scenes", "a non-empty list")


def test_the_message_is_one_line_naming_source_field_and_allowed():
    err = InputError("suite.toml", "scenes", "a non-empty list")
    assert str(err) == "suite.toml: scenes: a non-empty list" and "\n" not in str(err)


def test_an_input_error_in_a_worker_reaches_the_parent_whole():
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        with pytest.raises(InputError) as caught:
            pool.submit(_raise, "my.toml").result()
    err = caught.value
    assert (err.source, err.field, err.allowed) == ("my.toml", "scenes", "a non-empty list")
