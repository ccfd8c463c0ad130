"""Signal sources: the real Myo folder, tables and NPZ, the synthetic generator, UDP datagrams."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest
from pydantic import ValidationError

from sparsectl.plugins.inputs.semg.sources import (
    MUSCLES,
    PACKET_HEADER,
    FileSourceConfig,
    RecordingError,
    SyntheticSourceConfig,
    UdpReceiver,
    UdpSourceConfig,
    encode_packet,
    load_file,
    synthesize,
)

MYO_CLASSES = ("Hand_Close", "Hand_Open", "No_Motion", "Wrist_Extension", "Wrist_Flexion")


def test_myo_folder_layout_with_labels_from_metadata(shared_data):
    rec = load_file(FileSourceConfig(path=str(shared_data / "emg_myo_one_subject"), fs=200.0))
    assert rec.n_channels == 8 and rec.fs == 200.0
    assert rec.classes == MYO_CLASSES
    assert sorted(set(rec.trial.tolist())) == [1, 2, 3, 4, 5, 6]
    assert sorted(set(rec.repetition.tolist())) == [0, 1]
    assert len(set(rec.segment.tolist())) == 60  # 6 trials x 5 classes x 2 repetitions
    # each file is about 3 s at 200 Hz; the first file of trial 1 is R_0_C_0 (600 rows)
    first = rec.segment == rec.segment[0]
    assert first.sum() == 600 and set(rec.labels[first]) == {"Hand_Close"}
    assert np.all(np.abs(rec.data) <= 128)  # the Myo's int8 counts
    only = load_file(
        FileSourceConfig(path=str(shared_data / "emg_myo_one_subject"), fs=200.0, trials=[5])
    )
    assert set(only.trial.tolist()) == {5}


def test_folder_label_from_file_name_without_metadata(tmp_path):
    for cls in (0, 1):
        d = tmp_path / "trial_1"
        d.mkdir(exist_ok=True)
        np.savetxt(d / f"R_0_C_{cls}.csv", np.full((20, 2), cls + 1.0), delimiter=",")
    rec = load_file(
        FileSourceConfig(
            path=str(tmp_path), fs=100.0, metadata_name=None, class_names={"1": "open"}
        )
    )
    assert rec.classes == ("0", "open") and rec.data.shape == (40, 2)
    with pytest.raises(RecordingError, match="no file matches"):
        load_file(FileSourceConfig(path=str(tmp_path), fs=100.0, file_pattern=r"nothing_here"))


def test_table_with_time_label_and_channel_columns(tmp_path):
    path = tmp_path / "rec.tsv"
    t = np.arange(100) * 0.002  # 500 Hz
    rows = ["time\tlabel\ta\tb\tunused"]
    rows += [f"{ti:.4f}\t{'rest' if i < 50 else 'fist'}\t{i}\t{-i}\t9" for i, ti in enumerate(t)]
    path.write_text("\n".join(rows) + "\n")
    cfg = FileSourceConfig(
        path=str(path),
        fs=None,
        time_column="time",
        label_column="label",
        channel_columns=["a", "b"],
    )
    rec = load_file(cfg)
    assert rec.fs == pytest.approx(500.0)
    assert rec.channel_names == ("a", "b")
    assert rec.classes == ("fist", "rest")
    np.testing.assert_array_equal(rec.data[:3], [[0, 0], [1, -1], [2, -2]])
    bad = FileSourceConfig(path=str(path), fs=None, time_column="tme")
    with pytest.raises(RecordingError, match="no column 'tme'"):
        load_file(bad)
    with pytest.raises(RecordingError, match="not found"):
        load_file(FileSourceConfig(path=str(tmp_path / "missing.csv"), fs=100.0))


def test_npz_layout(tmp_path):
    data = np.random.default_rng(0).normal(size=(300, 3))
    labels = np.repeat(["a", "b", "c"], 100)
    np.savez(tmp_path / "r.npz", data=data, labels=labels, fs=np.array(1000.0), trial=np.zeros(300))
    rec = load_file(FileSourceConfig(path=str(tmp_path / "r.npz"), fs=None))
    assert rec.fs == 1000.0 and rec.classes == ("a", "b", "c")
    np.testing.assert_allclose(rec.data, data)


def test_synthetic_is_seeded_and_follows_the_protocol():
    cfg = SyntheticSourceConfig(repetitions=1, hold_s=2.0, rest_s=1.0)
    a = synthesize(cfg, np.random.default_rng(7))
    b = synthesize(cfg, np.random.default_rng(7))
    c = synthesize(cfg, np.random.default_rng(8))
    np.testing.assert_array_equal(a.data, b.data)
    assert not np.allclose(a.data, c.data)
    assert a.channel_names == MUSCLES and a.fs == 1000.0
    # rest 1 s, hold 2 s for each of close/open/pinch, then a final rest of 1 s
    assert a.data.shape[0] == 3 * 3000 + 1000
    labels = a.labels
    assert labels[0] == "relax" and labels[1000] == "close" and labels[4000] == "open"
    assert labels[7000] == "pinch" and labels[-1] == "relax"


def test_synthetic_muscles_follow_the_postures():
    cfg = SyntheticSourceConfig(repetitions=1, drift=0.0, variability=0.0)
    rec = synthesize(cfg, np.random.default_rng(1))

    def rms(label):
        steady = rec.labels == label
        return np.sqrt(np.mean(rec.data[steady][1000:] ** 2, axis=0))  # skip the onset

    close, open_, relax = rms("close"), rms("open"), rms("relax")
    ed, fds = 0, 1  # extensor digitorum, flexor digitorum superficialis
    assert close[fds] > 2 * close[ed]  # closing is flexor-driven
    assert open_[ed] > 2 * open_[fds]  # opening is extensor-driven
    assert np.all(relax < 0.2 * np.maximum(close, open_))
    # the signal is band-limited around 20-450 Hz with a 50 Hz hum on top
    spec = np.abs(np.fft.rfft(rec.data[rec.labels == "close"][:6000, fds]))
    freqs = np.fft.rfftfreq(6000, 1 / rec.fs)
    assert spec[(freqs > 60) & (freqs < 300)].mean() > 10 * spec[freqs < 5].mean()
    rest = rec.data[:4000, 0]
    rspec = np.abs(np.fft.rfft(rest))
    rf = np.fft.rfftfreq(4000, 1 / rec.fs)
    assert rspec[np.argmin(np.abs(rf - 50))] > 5 * np.median(rspec[(rf > 30) & (rf < 70)])


def test_synthetic_config_rejects_bad_values():
    with pytest.raises(ValidationError, match="onset_delay_s"):
        SyntheticSourceConfig(onset_delay_s=(0.3, 0.1))
    with pytest.raises(ValidationError):
        SyntheticSourceConfig(fs=0)
    with pytest.raises(ValidationError):
        SyntheticSourceConfig(postures=["wave"])


def test_udp_packets_parsed_gaps_counted_malformed_dropped():
    rx = UdpReceiver(UdpSourceConfig(n_channels=3))
    block = np.arange(12, dtype=float).reshape(4, 3)
    np.testing.assert_allclose(rx.parse(encode_packet(0, 0.0, block)), block)
    assert rx.parse(encode_packet(3, 0.0, block)) is not None  # 1 and 2 are missing
    assert rx.gaps == 2
    assert rx.parse(encode_packet(2, 0.0, block)) is None and rx.late == 1  # arrived too late
    good = encode_packet(4, 0.0, block)
    assert rx.parse(good[:10]) is None  # shorter than a header
    assert rx.parse(b"XXXX" + good[4:]) is None  # wrong magic
    assert rx.parse(good[:4] + bytes([9]) + good[5:]) is None  # unknown version
    assert rx.parse(encode_packet(4, 0.0, np.zeros((4, 2)))) is None  # 2 channels, not 3
    assert rx.parse(good[:-4]) is None  # payload does not match the header
    head = PACKET_HEADER.pack(b"SEMG", 1, 3, 0, 4, 0.0)
    assert rx.parse(head) is None  # no samples
    assert rx.malformed == 6
    assert rx.errors == {"short": 1, "magic": 1, "version": 1, "channels": 1, "size": 2}
    assert rx.received == 2 and rx.samples == 8
    assert struct.calcsize("<4sBBHId") == PACKET_HEADER.size == 20


def test_udp_receiver_on_a_loopback_socket():
    rx = UdpReceiver(UdpSourceConfig(n_channels=2, port=0))
    rx.open()
    try:
        host, port = rx.address
        assert host == "127.0.0.1" and port > 0
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for seq in range(5):
                tx.sendto(encode_packet(seq, seq * 0.01, np.full((10, 2), seq)), (host, port))
            tx.sendto(b"garbage", (host, port))
            got = np.zeros((0, 2))
            deadline = time.monotonic() + 2.0
            while got.shape[0] < 50 and time.monotonic() < deadline:
                got = np.vstack([got, rx.read()])
                time.sleep(0.005)
        finally:
            tx.close()
        assert got.shape == (50, 2)
        np.testing.assert_array_equal(got[::10, 0], [0, 1, 2, 3, 4])
        deadline = time.monotonic() + 1.0
        while rx.malformed == 0 and time.monotonic() < deadline:
            rx.read()
            time.sleep(0.005)
        assert rx.counters()["malformed"] == 1 and rx.counters()["gaps"] == 0
    finally:
        rx.close()
        rx.close()  # safe twice


def test_udp_host_must_be_loopback():
    with pytest.raises(ValidationError):
        UdpSourceConfig(host="0.0.0.0")


def test_myo_continuous_stream_as_an_unlabelled_table(shared_data):
    path = shared_data / "emg_myo_one_subject" / "stream" / "raw_emg.csv"
    rec = load_file(FileSourceConfig(path=str(path), fs=200.0))
    assert rec.data.shape == (4900, 8) and rec.fs == 200.0
    assert rec.classes == () and set(rec.segment.tolist()) == {0}
    np.testing.assert_array_equal(rec.data[0], [-14, -33, -35, -45, -19, -13, -7, -6])
