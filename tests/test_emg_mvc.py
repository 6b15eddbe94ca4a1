"""The EMG's MVC normalisation: robust to artefacts, from a dedicated MVC trial when given."""

import numpy as np
import pytest

from moca_drake.errors import InputError
from moca_drake.human.emg import EmgConfig, EmgProcessor, co_contraction, mvc_from_recording, reject_artefacts
from moca_drake.devices.emg_csv import EmgCsvError, read_emg_csv
from moca_drake.devices.operator_source import OperatorSource, _recorded_mvc
from test_tele_impedance import synthetic_emg

FS = 1000.0


def _session(rng, burst_at=None, burst_amplitude=1e6, burst_s=0.02):
    """12 s of biceps and triceps: rest (0.1), 3 s of maximal co-contraction (1.0) from 2 s, rest,
    3 s of co-contraction at 0.86 from 7 s; optionally a burst of a loose electrode on both."""
    t = np.arange(0.0, 12.0, 1.0 / FS)
    a = np.full(t.size, 0.1)
    a[(t >= 2.0) & (t < 5.0)] = 1.0
    a[(t >= 7.0) & (t < 10.0)] = 0.86
    x = synthetic_emg(rng, np.column_stack([a, a]))
    if burst_at is not None:
        k = (t >= burst_at) & (t < burst_at + burst_s)
        x[k] = burst_amplitude * rng.normal(0.0, 1.0, (int(k.sum()), 2))
    return t, x


def _median_a_cc(processor, x, t, t0=7.5, t1=9.5):
    state = processor.initial_state()
    a, _ = processor.process(x, state)
    return float(np.median(co_contraction(a)[(t >= t0) & (t < t1)]))


def test_an_artefact_burst_neither_becomes_the_mvc_nor_masks_co_contraction():
    """A 20 ms burst at 1e6 (a loose electrode) in a 12 s recording: with artefact rejection the MVC
    equals the clean recording's within 2% (its samples and the band-pass's ringing are rejected,
    the real EMG is not), so the co-contraction at 0.86 of maximal reads as in the clean recording;
    without rejection the burst's envelope is the 99th percentile and the co-contraction reads 0."""
    processor = EmgProcessor(EmgConfig(sample_rate=FS))
    t, clean = _session(np.random.default_rng(3))
    _, burst = _session(np.random.default_rng(3), burst_at=1.0)
    mvc_clean = mvc_from_recording(processor, clean, reject=False)
    mvc = mvc_from_recording(processor, burst)
    np.testing.assert_allclose(mvc, mvc_clean, rtol=0.02)
    assert np.all(mvc_from_recording(processor, burst, reject=False) > 100.0 * mvc_clean)

    _, rejected = reject_artefacts(processor, burst)
    in_burst = (t >= 1.0) & (t < 1.02)
    assert rejected[in_burst].all()
    assert rejected[np.abs(t - 1.01) > 0.2].mean() < 1e-3  # real EMG is kept
    _, rejected_clean = reject_artefacts(processor, clean)
    assert rejected_clean.mean() < 1e-3

    a_clean = _median_a_cc(EmgProcessor(EmgConfig(sample_rate=FS, mvc=list(mvc_clean))), clean, t)
    a_robust = _median_a_cc(EmgProcessor(EmgConfig(sample_rate=FS, mvc=list(mvc))), burst, t)
    a_naive = _median_a_cc(EmgProcessor(EmgConfig(sample_rate=FS, mvc=list(
        mvc_from_recording(processor, burst, reject=False)))), burst, t)
    assert 0.5 < a_clean <= 1.0  # 0.86 of maximal over the 99th percentile of the maximal envelope
    assert a_robust == pytest.approx(a_clean, rel=0.03)
    assert a_naive < 0.01


def _write(path, t, x):
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="time_s,biceps,triceps", comments="")
    return read_emg_csv(path)


def test_an_mvc_trial_sets_the_normalisation(tmp_path):
    """With a dedicated MVC trial the normalisation is the trial's (a recording of gentle work
    would otherwise normalise by its own, much smaller, effort); a trial at another sample rate
    is refused naming it."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 1.0 / FS)
    gentle = _write(tmp_path / "session.csv", t, synthetic_emg(rng, np.full((t.size, 2), 0.2)))
    trial = _write(tmp_path / "mvc.csv", t, synthetic_emg(rng, np.ones((t.size, 2))))
    processor = EmgProcessor(EmgConfig(sample_rate=FS))
    from_trial = _recorded_mvc(EmgConfig(), gentle, trial)
    np.testing.assert_array_equal(from_trial, mvc_from_recording(processor, trial.samples))
    own = _recorded_mvc(EmgConfig(), gentle)
    np.testing.assert_allclose(own / from_trial, 0.2, rtol=0.1)  # the activations' ratio
    t2 = np.arange(0.0, 4.0, 1.0 / 2000.0)
    fast = _write(tmp_path / "mvc_2k.csv", t2, synthetic_emg(rng, np.ones((t2.size, 2)), fs=2000.0))
    with pytest.raises(EmgCsvError, match="mvc_2k.csv.*2000 Hz.*1000 Hz"):
        _recorded_mvc(EmgConfig(), gentle, fast)


def test_the_operator_option_takes_an_mvc_trial():
    source = OperatorSource.Parse("mvnx:walk.mvnx,emg:walk.csv,mvc:mvc.csv")
    assert (source.mvnx, source.emg, source.mvc) == ("walk.mvnx", "walk.csv", "mvc.csv")
    for bad, message in (("mvnx:walk.mvnx,mvc:mvc.csv", "needs the recording's emg"),
                         ("mvnx:walk.mvnx,emg:a.csv,emg:b.csv", "emg:FILE and then mvc:FILE"),
                         ("mvnx:walk.mvnx,emg:", "emg: needs a file name")):
        with pytest.raises(InputError, match=message):
            OperatorSource.Parse(bad)
