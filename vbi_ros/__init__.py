"""vbi_ros: acquisition and live modal prediction for a vehicle-bridge-interaction rig.

Layout (dependencies point downwards only):

* ``vbi_ros.cli``       -- the ``vbi`` command (parses, calls library functions, prints)
* ``vbi_ros.nodes``     -- rclpy node shells (drivers, predictor, recorder, replay)
* ``vbi_ros.sim``       -- simulated rig and protocol-level device emulators
* ``vbi_ros.rig``       -- the rig description (config/rig.yaml) and model updating
* ``vbi_ros.model``     -- physics core: modal bases, vehicles, Newmark solver, closed forms
* ``vbi_ros.devices``   -- device codecs and transports (no ROS)
* ``vbi_ros.analysis``  -- spectra, identification, speed estimation (no ROS)
"""

__version__ = "0.1.0"
