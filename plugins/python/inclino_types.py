"""inclino's shared-memory payloads as ctypes structures (the layout in docs/interfaces.md,
held on the Rust side by `layout_is_stable`). Import these to subscribe from Python."""

import ctypes


class BatchHeader(ctypes.Structure):
    """User header of every batch: per-publisher batch sequence, source id, sample count."""

    _fields_ = [
        ("batch_seq", ctypes.c_uint64),
        ("source_id", ctypes.c_uint64),
        ("sample_count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "inclino::BatchHeader"


class RawSample(ctypes.Structure):
    """One raw sample (signals in the sensor's raw units; NaN for a failed reading)."""

    _fields_ = [
        ("t_s", ctypes.c_double),
        ("seq", ctypes.c_uint64),
        ("channel", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("accel_raw", ctypes.c_double * 3),
        ("mag_raw", ctypes.c_double * 3),
        ("gyro_raw", ctypes.c_double * 3),
        ("temp_c", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "inclino::RawSample"


class OrientationSample(ctypes.Structure):
    """One result sample: degrees, g, nT; NaN where the results CSV has an empty cell."""

    _fields_ = [
        ("t_s", ctypes.c_double),
        ("seq", ctypes.c_uint64),
        ("channel", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("zenith_deg", ctypes.c_double),
        ("azimuth_deg", ctypes.c_double),
        ("sighting_deg", ctypes.c_double),
        ("heading_deg", ctypes.c_double),
        ("tilt1_deg", ctypes.c_double),
        ("tilt2_deg", ctypes.c_double),
        ("gravity_g", ctypes.c_double),
        ("field_nt", ctypes.c_double),
        ("dip_deg", ctypes.c_double),
        ("true_azimuth_deg", ctypes.c_double),
        ("gyro_azimuth_deg", ctypes.c_double),
        ("temp_c", ctypes.c_double),
        ("zenith_sd_deg", ctypes.c_double),
        ("azimuth_sd_deg", ctypes.c_double),
        ("sighting_sd_deg", ctypes.c_double),
        ("tilt1_change_deg", ctypes.c_double),
        ("tilt2_change_deg", ctypes.c_double),
        ("tilt_change_deg", ctypes.c_double),
        ("tilt_change_direction_deg", ctypes.c_double),
        ("tilt_change_rate_deg_per_day", ctypes.c_double),
        ("displacement_mm", ctypes.c_double),
        ("alarm_level", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "inclino::OrientationSample"


class EventSample(ctypes.Structure):
    """One event; see docs/interfaces.md for kinds and values."""

    _fields_ = [
        ("t_s", ctypes.c_double),
        ("seq", ctypes.c_uint64),
        ("channel", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("level", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("values", ctypes.c_double * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "inclino::EventSample"


assert ctypes.sizeof(BatchHeader) == 24
assert ctypes.sizeof(RawSample) == 104
assert ctypes.sizeof(OrientationSample) == 200
assert ctypes.sizeof(EventSample) == 80


def samples(sample, element_type):
    """The elements of a received slice sample, as a ctypes array (no copy).

    In iceoryx2 0.10's Python binding, `sample.payload()` of a slice published from Rust
    reports `len()` in bytes, not elements (seen here: 9216 for 64 samples of 144 bytes;
    eclipse-iceoryx/iceoryx2#1533): the binding sizes the Python `Slice` from the
    payload's byte size, while the sample header's `number_of_elements` is right. So the
    array is built from the element count instead, cross-checked three ways: the batch's
    own `sample_count`, the header's `number_of_elements`, and the byte size.
    """
    header = sample.user_header().contents
    count = header.sample_count
    reported = sample.header.number_of_elements
    if reported != count:
        raise ValueError(f"header says {reported} elements, batch header says {count}")
    size = sample.payload().len()
    if size not in (count, count * ctypes.sizeof(element_type)):
        raise ValueError(f"payload of {size} for {count} samples of {ctypes.sizeof(element_type)} bytes")
    array = (element_type * count).from_address(sample.payload_ptr)
    return header, array
