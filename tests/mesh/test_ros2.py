"""ROS 2 over rmw_zenoh's keys: key expressions, tokens, attachments and type hashes against rmw_zenoh's own
documentation and bytes, and the ros2 service's payloads decoded with rosbags to the poses our messages carried."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="ROS 2 output is the optional 'ros2' extra")
pytest.importorskip("xxhash", reason="ROS 2 output is the optional 'ros2' extra")

from rfcompass.ros2 import messages as rosmsg
from rfcompass.ros2 import rmw_zenoh as rz

STRING = "std_msgs/msg/String"
# rmw_zenoh docs/design.md ("Topic and Service name mapping", "Graph Cache"), demo_nodes_cpp's talker/listener
DOC_STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DOC_KEYS = {
    "/chatter": "0/chatter/std_msgs::msg::dds_::String_/" + DOC_STRING_HASH,
    "/robot1/chatter": "0/robot1/chatter/std_msgs::msg::dds_::String_/" + DOC_STRING_HASH,
}
DOC_LISTENER_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DOC_TALKER_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
                  "std_msgs::msg::dds_::String_/" + DOC_STRING_HASH + "/::,7:,:,:,,")
DOC_LISTENER_SUB = ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
                    "std_msgs::msg::dds_::String_/" + DOC_STRING_HASH + "/::,10:,:,:,,")
# Bytes of rmw_zenoh_cpp 0.2.13 (Jazzy): the demo talker's /chatter token and the attachment of one of its samples
TALKER_TOKEN = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
                "String_/" + DOC_STRING_HASH + "/::,7:,:,:,,")
TALKER_ATTACHMENT = bytes.fromhex("0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748")
# RIHS01 hashes of ROS 2 Jazzy (REP-2011), as `ros2 topic info -v` reports them for these types
JAZZY_HASHES = {
    "geometry_msgs/msg/PoseWithCovarianceStamped":
        "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


def test_type_hashes_are_jazzys():
    store = rz.typestore()
    assert rz.type_hash(STRING, store) == DOC_STRING_HASH
    for ros_type, expected in JAZZY_HASHES.items():
        assert rz.type_hash(ros_type, store) == expected


def test_keys_and_tokens_are_rmw_zenohs_documented_format():
    for topic, key in DOC_KEYS.items():
        assert rz.topic_key(0, topic, STRING, DOC_STRING_HASH) == key
    assert rz.Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", "listener").token() == DOC_LISTENER_NODE
    talker = rz.Node(2, "8b20917502ee955ac4476e0266340d5c", "talker")
    assert talker.entity_token(10, rz.PUBLISHER, "/chatter", STRING, DOC_STRING_HASH, rz.Qos(depth=7)) == \
        DOC_TALKER_PUB
    listener = rz.Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", "listener")
    assert listener.entity_token(10, rz.SUBSCRIPTION, "/chatter", STRING, DOC_STRING_HASH, rz.Qos(depth=10)) == \
        DOC_LISTENER_SUB
    # transient local, depth 1 (a /tf_static publisher)
    assert rz.Qos(durability=rz.TRANSIENT_LOCAL, depth=1).keyexpr() == ":1:,1:,:,:,,"
    assert rz.dds_type_name("tf2_msgs/msg/TFMessage") == "tf2_msgs::msg::dds_::TFMessage_"
    with pytest.raises(ValueError, match="fully qualified"):
        rz.topic_key(0, "chatter", STRING, DOC_STRING_HASH)


def test_gid_and_attachment_are_rmw_zenoh_cpps_bytes():
    seq, stamp, gid = rz.decode_attachment(TALKER_ATTACHMENT)
    assert seq == 3 and gid == rz.gid(TALKER_TOKEN)
    assert rz.attachment(seq, stamp, gid) == TALKER_ATTACHMENT
    assert rz.Node(87, "78cf7f7f723020cd89f943acf3eb2710", "talker").entity_token(
        11, rz.PUBLISHER, "/chatter", STRING, DOC_STRING_HASH, rz.Qos(depth=7)) == TALKER_TOKEN
    with pytest.raises(ValueError, match="8 \\+ 8 \\+ 1"):
        rz.decode_attachment(TALKER_ATTACHMENT[:-1])


def test_planar_covariance_and_unknown_yaw():
    cov = np.array([[1e-4, 2e-5, 3e-6], [2e-5, 4e-4, 5e-6], [3e-6, 5e-6, 9e-3]])
    full = rosmsg.planar_covariance(cov).reshape(6, 6)
    np.testing.assert_array_equal(full[np.ix_([0, 1, 5], [0, 1, 5])], cov)
    assert full[2, 2] == full[3, 3] == full[4, 4] == 0.0
    no_yaw = rosmsg.planar_covariance(cov, yaw_known=False).reshape(6, 6)
    assert no_yaw[5, 5] == rosmsg.UNKNOWN_VARIANCE and no_yaw[0, 5] == 0.0 and no_yaw[0, 1] == 2e-5


def test_estimate_without_yaw_and_names_ros_refuses():
    from rfcompass.mesh import codec

    store = rz.typestore()
    build = rosmsg.Builder(store)
    body = codec.decode(estimate_payload(yaw=None)).body
    msg = store.deserialize_cdr(build.cdr(build.pose_with_covariance(body, 5, "youbot/base"), rosmsg.POSE),
                                rosmsg.POSE)
    q = msg.pose.pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
    assert msg.pose.covariance[35] == rosmsg.UNKNOWN_VARIANCE
    assert rz.ros_chunk("leg-3.b") == "leg_3_b" and rz.ros_chunk("3d") == "n3d"
    with pytest.raises(ValueError, match="no pose"):
        build.pose_with_covariance({**body, "status": "infeasible"}, 5, "youbot/base")


# -- the service over Zenoh --------------------------------------------------------------------------------

zenoh = pytest.importorskip("zenoh")


def estimate_payload(part="table_leg_3", x=1.25, y=-0.4, yaw=0.3, stamp=1_700_000_000_123_456_789):
    from rfcompass.mesh import codec

    cov = np.diag([4e-4, 9e-4, 1e-2 if yaw is not None else 0.0])
    return codec.encode("rfc.estimate", {
        "robot": "youbot", "part": part, "sweep_id": "s1", "status": "ok", "message": "", "moves": 1,
        "window_travel": 0.0, "x": x, "y": y, "yaw": yaw, "phi": math.atan2(y, x), "distance": math.hypot(x, y),
        "uncertainty": {"sigma_x": 0.02, "sigma_y": 0.03, "sigma_yaw": None if yaw is None else 0.1, "radius": 0.05,
                        "covariance": cov},
        "epsilon": 0.0, "used": 10, "dropped": 0, "solve_ms": 1.0}, frame="youbot/base", stamp_ns=stamp)


def odom_payload(seq=4, stamp=1_700_000_001_000_000_000):
    from rfcompass.mesh import codec

    return codec.encode("rfc.odom", {"robot": "youbot", "seq": seq, "pose": {"x": 0.5, "y": 0.25, "yaw": -0.2},
                                     "covariance": np.diag([1e-4, 2e-4, 3e-4]), "travel": 0.6, "moving": False},
                        frame="youbot/odom", stamp_ns=stamp)


@pytest.mark.mesh
def test_service_publishes_on_rmw_zenoh_keys_with_tokens_and_attachments(threaded, session):
    from rfcompass.mesh import keys
    from rfcompass.ros2.service import Settings, start

    settings = Settings(domain_id=7)
    store = rz.typestore()
    got: dict[str, list] = {}
    tokens: set[str] = set()
    cond = threading.Condition()

    def on_data(sample):
        with cond:
            got.setdefault(str(sample.key_expr), []).append(
                (sample.payload.to_bytes(), sample.attachment.to_bytes() if sample.attachment else None))
            cond.notify_all()

    def on_token(sample):
        with cond:
            (tokens.add if sample.kind == zenoh.SampleKind.PUT else tokens.discard)(str(sample.key_expr))
            cond.notify_all()

    pose_key = rz.topic_key(7, "/rfcompass/youbot/estimate/table_leg_3", rosmsg.POSE, JAZZY_HASHES[rosmsg.POSE])
    odom_key = rz.topic_key(7, "/rfcompass/youbot/odom", rosmsg.ODOMETRY, JAZZY_HASHES[rosmsg.ODOMETRY])
    tf_key = rz.topic_key(7, "/tf", rosmsg.TF, JAZZY_HASHES[rosmsg.TF])
    data_sub = session.declare_subscriber("7/**", on_data)
    live_sub = session.liveliness().declare_subscriber("@ros2_lv/7/**", on_token, history=True)
    try:
        with threaded("ros2", lambda svc: start(svc, settings), settings) as svc:
            est_pub = session.declare_publisher(keys.ESTIMATE.key(robot="youbot", part="table_leg_3"))
            odom_pub = session.declare_publisher(keys.ODOM.key(robot="youbot"))
            try:
                with cond:
                    assert cond.wait_for(lambda: any("/NN/" in t for t in tokens), 15), tokens
                def tf_pairs():
                    return {(t.header.frame_id, t.child_frame_id) for p, _ in got.get(tf_key, ())
                            for t in store.deserialize_cdr(p, rosmsg.TF).transforms}

                def complete():
                    return pose_key in got and odom_key in got and {("youbot/base", "table_leg_3"),
                                                                    ("youbot/odom", "youbot/base")} <= tf_pairs()

                # ours reach the service once its subscriptions are known: send until the ROS side has them
                with cond:
                    for _ in range(100):
                        est_pub.put(estimate_payload())
                        odom_pub.put(odom_payload())
                        if cond.wait_for(complete, 0.2):
                            break
                    assert complete(), sorted(got)
                    # a publisher's liveliness token may reach us a moment after its first samples
                    wanted = {"%rfcompass%youbot%estimate%table_leg_3", "%rfcompass%youbot%odom", "%tf"}
                    cond.wait_for(lambda: wanted <= {t.split("/")[9] for t in tokens if "/MP/" in t}, 10)
                    snapshot = {k: list(v) for k, v in got.items()}
                    token_set = set(tokens)
            finally:
                est_pub.undeclare()
                odom_pub.undeclare()
            zid = str(svc.session.zid())
    finally:
        data_sub.undeclare()
        live_sub.undeclare()

    node = rz.Node(7, zid, "rfcompass")
    assert node.token() in token_set
    publishers = {t for t in token_set if "/MP/" in t}
    assert {t.split("/")[9] for t in publishers} >= {"%rfcompass%youbot%estimate%table_leg_3", "%rfcompass%youbot%odom",
                                                      "%tf"}
    by_topic = {t.split("/")[9]: t for t in publishers}
    for key, mangled in ((pose_key, "%rfcompass%youbot%estimate%table_leg_3"), (odom_key, "%rfcompass%youbot%odom"),
                         (tf_key, "%tf")):
        token = by_topic[mangled]
        assert token.startswith(f"@ros2_lv/7/{zid}/0/") and token.split("/")[10:12] == key.split("/")[-2:]
        for n, (_payload, att) in enumerate(snapshot[key], 1):
            seq, _stamp, gid = rz.decode_attachment(att)
            assert seq == n and gid == rz.gid(token)

    pose = store.deserialize_cdr(snapshot[pose_key][0][0], rosmsg.POSE)
    assert pose.header.frame_id == "youbot/base"
    assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert (pose.pose.pose.position.x, pose.pose.pose.position.y) == (1.25, -0.4)
    assert rosmsg.yaw_of(pose.pose.pose.orientation) == pytest.approx(0.3)
    cov = np.asarray(pose.pose.covariance).reshape(6, 6)
    assert (cov[0, 0], cov[1, 1], cov[5, 5]) == (4e-4, 9e-4, 1e-2)

    odom = store.deserialize_cdr(snapshot[odom_key][0][0], rosmsg.ODOMETRY)
    assert (odom.header.frame_id, odom.child_frame_id) == ("youbot/odom", "youbot/base")
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (0.5, 0.25)
    assert rosmsg.yaw_of(odom.pose.pose.orientation) == pytest.approx(-0.2)

    frames = {}
    for payload, _att in snapshot[tf_key]:
        for t in store.deserialize_cdr(payload, rosmsg.TF).transforms:
            frames[(t.header.frame_id, t.child_frame_id)] = t.transform
    part = frames[("youbot/base", "table_leg_3")]
    assert (part.translation.x, part.translation.y) == (1.25, -0.4)
    assert rosmsg.yaw_of(part.rotation) == pytest.approx(0.3)
    assert ("youbot/odom", "youbot/base") in frames
