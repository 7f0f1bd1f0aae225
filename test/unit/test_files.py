"""The one atomic-write helper: what a reader sees of a result file."""
import os
import stat


def test_result_files_follow_the_umask(tmp_path):
    from gear_rig_sim.common.files import atomic_write_text
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / 'x.json', '{}')
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / 'x.json').stat().st_mode) == 0o644
