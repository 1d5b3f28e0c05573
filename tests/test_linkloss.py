"""sitl.linkloss: the burst-loss channel has the loss and burst length it is asked for, keeps order under
jitter, and the relay carries whole MAVLink frames each way through its channels."""
from __future__ import annotations

import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.linkloss import Channel, LossyRelay, split_frames


def test_channel_loses_its_share_in_bursts_of_the_asked_mean_length():
    ch = Channel(loss=0.3, burst=4.0, seed=7)
    passed = [ch.passes() for _ in range(200_000)]
    assert ch.lost / ch.sent == pytest.approx(0.3, abs=0.01)
    bursts, run = [], 0
    for ok in passed:
        if not ok:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    assert sum(bursts) / len(bursts) == pytest.approx(4.0, rel=0.05)


def test_the_same_seed_drops_the_same_frames_and_no_loss_drops_none():
    a, b = Channel(loss=0.1, seed=3), Channel(loss=0.1, seed=3)
    assert [a.passes() for _ in range(5000)] == [b.passes() for _ in range(5000)]
    clean = Channel()
    assert all(clean.passes() for _ in range(5000)) and clean.lost == 0


def test_jitter_never_reorders_and_delay_is_in_vehicle_time():
    ch = Channel(delay=0.1, jitter=0.09, seed=1)
    dues = [ch.due(i * 0.001, time_scale=5.0) for i in range(1000)]
    assert dues == sorted(dues)
    assert min(d - i * 0.001 for i, d in enumerate(dues)) >= (0.1 - 0.09) / 5 - 1e-12


@pytest.mark.parametrize("kw", [dict(loss=1.0), dict(burst=0.5), dict(delay=0.01, jitter=0.02)])
def test_impossible_channels_are_refused(kw):
    with pytest.raises(ValueError):
        Channel(**kw)


def _frames(n, v1):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        out.append(mav.heartbeat_encode(2, 3, 0, i, 4).pack(mav, force_mavlink1=v1))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_split_frames_takes_whole_v1_and_v2_frames_and_keeps_a_partial_one():
    v1, v2 = _frames(1, True)[0], _frames(1, False)[0]
    buf = bytearray(b"junk" + v1 + v2 + v1[:5])
    assert split_frames(buf) == [(1, v1), (2, v2)]
    assert bytes(buf) == v1[:5]


def _recv_all(sock, until):
    got = []
    while time.monotonic() < until:
        try:
            got.append(sock.recvfrom(4096)[0])
        except socket.timeout:
            pass
    return got


def test_udp_relay_loses_the_share_asked_each_way_and_drops_mavlink2_for_a_solo():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.05)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.05)
    down, up = Channel(loss=0.3, burst=2, delay=0.02, seed=5), Channel(seed=6)
    with LossyRelay(gcs.getsockname()[1], down, up, udp=True, mavlink1_only=True) as relay:
        frames = _frames(400, True)

        def send():
            for f in frames + _frames(10, False):
                vehicle.sendto(f, ("127.0.0.1", relay.vehicle_port))
                time.sleep(0.0005)
        sender = threading.Thread(target=send)
        sender.start()  # read while it sends: a full socket buffer would lose datagrams the relay did not drop
        got = _recv_all(gcs, time.monotonic() + 1.0)
        sender.join()
        assert 0.15 < 1 - len(got) / 400 < 0.45 and relay.dropped_v2_from_vehicle == 10
        order = [frames.index(f) for f in got]
        assert order == sorted(set(order))  # order kept, nothing twice, as one radio link keeps it
        gcs.sendto(frames[0], ("127.0.0.1", relay.port))
        assert _recv_all(vehicle, time.monotonic() + 0.5) == [frames[0]]  # back to where the vehicle sent from
        stats = relay.stats()
    assert stats["vehicle_to_gcs"]["frames"] == 400 and stats["vehicle_to_gcs"]["lost"] == 400 - len(got)
