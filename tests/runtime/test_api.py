from raptor.errors import RaptorError
from raptor.runtime.api import VERBS, CommandError, ErrorCode, LinkConfig, NullSink


def test_command_error_carries_code_and_reason():
    err = CommandError(ErrorCode.INVALID_STATE, "cannot resume from estop")
    assert isinstance(err, RaptorError)
    assert err.to_json() == {"code": "invalid-state", "reason": "cannot resume from estop"}
    assert str(err) == "invalid-state: cannot resume from estop"


def test_link_config_defaults_are_loopback_only():
    cfg = LinkConfig(robot_name="r1")
    assert all("127.0.0.1" in e for e in cfg.listen)
    assert "set-pose" in VERBS
    NullSink().publish_pose({})
