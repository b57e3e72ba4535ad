"""The shared error hierarchy: codes, statuses, wire bodies and pickling (worker processes send them back)."""

from __future__ import annotations

import pickle

import pytest

from api import errors
from sre.errors import InvalidPoseError

ALL = [errors.UndecodableBodyError, errors.UnauthorizedError, errors.NotFoundError, errors.MethodNotAllowedError,
       errors.PayloadTooLargeError, errors.UnsupportedMediaTypeError, errors.InvalidRequestError,
       errors.QueueFullError, errors.MemoryFullError, errors.InternalServerError, errors.NotReadyError,
       errors.WorkerLostError, errors.ServerTimeoutError]


@pytest.mark.parametrize("cls", ALL)
def test_body_round_trips_to_the_same_class(cls):
    err = cls("boom", field="points.dtype")
    assert err.to_body() == {"error": {"code": err.code, "message": "boom", "field": "points.dtype"}}
    back = errors.error_from_body(err.status, err.to_body())
    assert type(back) is cls and back.field == "points.dtype" and back.message == "boom"
    assert errors.ERROR_CODES[err.code] == err.status


@pytest.mark.parametrize("err", [errors.PayloadTooLargeError("n", field="points", code="too_many_points"),
                                 errors.InvalidRequestError("bad", field="layers"),
                                 InvalidPoseError("zero quaternion", field="pose.orientation")])
def test_errors_pickle_with_their_fields(err):
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is type(err) and str(back) == str(err) and back.field == err.field
    if isinstance(err, errors.APIError):
        assert back.code == err.code and back.status == err.status


def test_unknown_bodies_map_by_status():
    e = errors.error_from_body(429, "<html>busy</html>")
    assert isinstance(e, errors.QueueFullError) and "busy" in e.message
    e = errors.error_from_body(502, {"detail": "bad gateway"})
    assert type(e) is errors.UnexpectedResponseError and e.status == 502
    e = errors.error_from_body(413, {"error": {"code": "too_many_points", "message": "m"}})
    assert isinstance(e, errors.PayloadTooLargeError) and e.code == "too_many_points" and e.field is None


def test_hierarchy():
    assert issubclass(errors.InvalidRequestError, ValueError)
    assert issubclass(errors.RequestTimeoutError, errors.TransportError)
    assert all(issubclass(c, errors.APIError) for c in ALL)
    assert "field='f'" in repr(errors.InvalidRequestError("m", field="f"))
    assert issubclass(errors.MemoryFullError, errors.QueueFullError)   # a client that retries 429s retries both


def test_every_class_with_a_code_is_in_error_codes():
    codes = {c.code: c.status for c in ALL}
    assert codes.items() <= errors.ERROR_CODES.items()
    assert errors.ERROR_CODES["worker_lost"] == 503 and errors.ERROR_CODES["memory_full"] == 429


def test_retryable_answers_are_429_and_503():
    assert {c.code for c in ALL if c.retryable} == {"queue_full", "memory_full", "not_ready", "worker_lost"}
    assert errors.error_from_body(503, {"error": {"code": "worker_lost", "message": "m"}}).retryable
