"""`etts data demos`: flags refused before anything starts."""

import pytest


def test_record_steps_without_a_takeover_is_refused_with_the_reason(tmp_path, capsys):
    from etts.cli.libero import demos_main

    with pytest.raises(SystemExit) as e:
        demos_main(["--out", str(tmp_path / "d"), "--record-steps", "5"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--record-steps" in err and "needs --takeover CKPT" in err
    assert not (tmp_path / "d").exists()  # nothing was started
