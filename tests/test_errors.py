import pytest

import fieldcount
from fieldcount import errors


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [
        (errors.ConfigError, ValueError),
        (errors.ScenarioError, ValueError),
        (errors.InputFileError, OSError),
        (errors.TelemetryError, ValueError),
        (errors.VideoError, ValueError),
        (errors.SyncError, ValueError),
        (errors.GeometryError, ValueError),
        (errors.EvaluationError, ValueError),
    ],
)
def test_every_error_is_a_fieldcount_error_and_a_builtin(cls, builtin):
    assert issubclass(cls, errors.FieldcountError)
    assert issubclass(cls, builtin)
    with pytest.raises(builtin):
        raise cls("x")


def test_public_api_lists_only_real_names():
    for name in fieldcount.__all__:
        assert hasattr(fieldcount, name), name
    assert fieldcount.__version__.count(".") == 2
