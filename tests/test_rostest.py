"""The rostest file runs under the real rostest tool (its own master on a port of its own)."""
import os
import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent


def test_tms_ts_rostest(tmp_path):
    env = dict(os.environ, TMS_ROSTEST_DIR=str(tmp_path), ROS_HOME=str(tmp_path / "ros_home"),
               ROS_PACKAGE_PATH=f"{HERE / 'rostest'}:{os.environ.get('ROS_PACKAGE_PATH', '')}")
    env.pop("ROS_MASTER_URI", None)  # rostest starts its own master
    proc = subprocess.run(["rostest", "--text", "tms_tests", "tms_ts.test"], env=env,
                          capture_output=True, text=True, timeout=150)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "SUCCESS" in out and "paper_example" in out
    # tms_ts.launch's recorder: a closed bag of the task scheduler's topics
    assert sorted(p.suffix for p in (tmp_path / "bags").iterdir()) == [".bag"], out[-4000:]
