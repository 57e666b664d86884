"""The node with car-body accelerometers: it subscribes to car_body/imu_<i>, publishes
comfort/validation and car/identified equal to the pipeline's outputs on the same data, and
reports the car body in its diagnostics. Callbacks are called directly (no DDS traffic), the
node is a real rclpy node (run under the DDS lock)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_node

from beam_comfort_ros.bag import cdr
from beam_comfort_ros.core.car_body_synth import synthesize_with_car_body
from beam_comfort_ros.core.params import Settings
from beam_comfort_ros.core.pipeline import ComfortPipeline
from beam_comfort_ros.ros import diagnostics as d
from beam_comfort_ros.ros.car_body_msgs import identified_from_msg, validation_from_msg

POSITIONS = [1.5, 6.5]
CAR = {"structure.first_bending_frequency_hz": 10.0, "suspension.bounce_frequency_hz": 1.2}


@pytest.fixture(scope="module")
def recording():
    rec, body = synthesize_with_car_body(Settings().replace(CAR), POSITIONS, seconds=70,
                                         rate_hz=250, seed=9, noise_mps2=0.02)
    return rec, body


def test_node_outputs_equal_pipeline_with_car_body(ros_context, recording) -> None:
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    rec, body = recording
    node = make_node(ros_context, parameter_overrides=[
        Parameter("car_body.positions_m", Parameter.Type.DOUBLE_ARRAY, POSITIONS)])
    try:
        assert node._settings.car_body.positions_m == tuple(POSITIONS)
        from rcl_interfaces.msg import ParameterType

        described = node.describe_parameter("car_body.positions_m")
        assert described.type == ParameterType.PARAMETER_DOUBLE_ARRAY and described.read_only
        subs = node.input_subscriptions
        assert {"car_body/imu_0", "car_body/imu_1"} <= set(subs)
        assert "car_body/imu_2" not in subs
        published: dict[str, list] = {"validation": [], "identified": []}
        node._pub_validation.publish = published["validation"].append
        node._pub_identified.publish = published["identified"].append
        ns = rec.imu_stamps_ns
        streams = {"front": rec.front_mps2, "rear": rec.rear_mps2,
                   "car_body/imu_0": body.accel_mps2[0], "car_body/imu_1": body.accel_mps2[1]}
        from geometry_msgs.msg import TwistStamped

        speed_msgs = []
        for t, v in zip(rec.speed_stamps_ns, rec.speed_mps, strict=True):
            m = TwistStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t), 1_000_000_000)
            m.twist.linear.x = float(v)
            speed_msgs.append(m)
        step = 1000
        k = 0
        for lo in range(0, ns.size, step):
            hi = min(lo + step, ns.size)
            while k < len(speed_msgs) and rec.speed_stamps_ns[k] <= ns[hi - 1]:
                subs["speed"].callback(speed_msgs[k])
                k += 1
            for name, values in streams.items():
                for blob in cdr.encode_imu_batch(ns[lo:hi], name, values[lo:hi]):
                    subs[name].callback(blob)
            node.process_pending()
        reports = {r.name: r for r in node.diagnostic_reports()}
    finally:
        node.destroy_node()
    pipeline = ComfortPipeline(Settings().replace({"car_body.positions_m": POSITIONS}))
    t = ns.astype(np.float64) / 1e9
    pipeline.push("speed", rec.speed_stamps_ns.astype(np.float64) / 1e9, rec.speed_mps)
    for name, values in streams.items():
        pipeline.push(name, t, values)
    want = [o for o in pipeline.pop_outputs() if o.car_body is not None]
    assert len(want) > 50 and len(published["validation"]) == len(want)
    for msg, o in zip(published["validation"], want, strict=True):
        assert isinstance(msg, JointState)
        x, measured, predicted = validation_from_msg(msg)
        assert x == POSITIONS and list(msg.name) == ["x=1.5m", "x=6.5m"]
        np.testing.assert_array_equal(measured, o.car_body.comfort_index_measured)
        np.testing.assert_array_equal(predicted, o.car_body.comfort_index_predicted)
    last = identified_from_msg(published["identified"][-1])
    ident = want[-1].car_body.identification
    assert ident is not None
    for v in ident.values:
        got = last[v.name]
        assert (math.isnan(got) and math.isnan(v.value)) or got == v.value
    status = reports["beam_comfort: car body"]
    assert status.level in (d.OK, d.WARN)
    values = dict(status.values)
    assert "c_I at x=1.5 m" in values and "N_MV vertical at x=6.5 m" in values
    inputs = dict(reports["beam_comfort: inputs"].values)
    assert inputs["car_body/imu_1 messages"] == str(ns.size)


def test_no_car_body_parameters_no_car_body_topics(ros_context) -> None:
    node = make_node(ros_context)
    try:
        assert not any(n.startswith("car_body/") for n in node.input_subscriptions)
        assert node._pub_validation is None
        assert "beam_comfort: car body" not in {r.name for r in node.diagnostic_reports()}
        assert node.get_parameter("car_body.positions_m").value in ([], ())
    finally:
        node.destroy_node()
