"""Sensing (layer 5): the contact-angle sensor, the force sensor, recordings, finger paths."""

from ._angle_sensor import AngleSensor as AngleSensor
from ._angle_sensor import measure_angles as measure_angles
from ._angle_sensor import sample_times as sample_times
from ._finger_path import canonical_push as canonical_push
from ._finger_path import push_from_positions as push_from_positions
from ._force_sensor import ForceSensor as ForceSensor
from ._force_sensor import contact_angle as contact_angle
from ._force_sensor import finger_force as finger_force
from ._force_sensor import sensor_force as sensor_force
from ._force_sensor import sensor_from_arrays as sensor_from_arrays
from ._force_sensor import sensor_reading as sensor_reading
from ._recording import RECORDING_COLUMNS as RECORDING_COLUMNS
from ._recording import Recording as Recording
from ._recording import RecordingError as RecordingError
from ._recording import check_recording as check_recording
from ._recording import read_recording as read_recording
from ._recording import write_recording as write_recording
