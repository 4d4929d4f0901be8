"""The displacement driver with the replay source registered (what the one-line hook in
source_factory will do): ``python replay_driver.py --ros-args -p source:=replay ...``."""
import sys

from vbi_ros.bags import replay_source

replay_source.register()

from vbi_ros.nodes import displacement_driver  # noqa: E402

if __name__ == "__main__":
    sys.exit(displacement_driver.main())
