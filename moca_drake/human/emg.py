"""Surface-EMG processing for the co-contraction index a_cc of Eq. (17).

Per channel, from raw samples at ``sample_rate`` (≥ 1 kHz): band-pass 20-450 Hz (4th-order
Butterworth; SENIAM's recommended band), full-wave rectification, a linear envelope by a 2nd-order
Butterworth low-pass at 3 Hz, and normalization by the envelope at maximum voluntary contraction
(MVC), clipped to [0, 1] (the ceiling: an effort above the calibration's counts as MVC). The MVC
comes from a dedicated MVC trial when there is one, else from the recording itself, in both cases
as the 99th percentile of the envelope after artefact rejection (mvc_from_recording,
reject_artefacts). The envelope cut-off used by the IIT group is not published; 3 Hz is in the
2-5 Hz range of tele-impedance work (REFERENCE_FACTS §4.3).

Co-contraction index: a_cc = min(a_BB, a_TB), the activation that biceps and triceps share; a
flexion or extension effort alone (one muscle active) does not stiffen the arm, co-contraction does.
(A weighted sum of the pair, the other definition in use, would also grow with a one-sided effort.)

The filters are causal and stateful, so a stream can be processed in blocks (one per capture
frame); the state is a plain array a LeafSystem keeps in its Context.
"""

from dataclasses import dataclass, field

from numba import njit
import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import butter, sosfilt


@njit(cache=True)
def _sosfilt_block(sos, x, zi, rectify_input):
    """scipy.signal.sosfilt(sos, x, axis=0, zi=zi) for a short block (transposed direct form II,
    section by section), in one native call; zi (sections, 2, channels) is updated in place. With
    ``rectify_input`` the filter runs on |x| (full-wave rectification)."""
    y = np.empty_like(x)
    n, channels = x.shape
    for c in range(channels):
        for i in range(n):
            v = abs(x[i, c]) if rectify_input else x[i, c]
            for k in range(sos.shape[0]):
                b0, b1, b2, a1, a2 = sos[k, 0], sos[k, 1], sos[k, 2], sos[k, 4], sos[k, 5]
                out = b0 * v + zi[k, 0, c]
                zi[k, 0, c] = b1 * v - a1 * out + zi[k, 1, c]
                zi[k, 1, c] = b2 * v - a2 * out
                v = out
            y[i, c] = v
    return y


@njit(cache=True)
def _process_block(bp, lp, x, state, mvc, bp_state_size):
    """EmgProcessor.process in one native call: (normalized activations, the filters' next state)."""
    channels = x.shape[1]
    zf_bp = state[:bp_state_size].copy().reshape(-1, 2, channels)
    zf_lp = state[bp_state_size:].copy().reshape(-1, 2, channels)
    y = _sosfilt_block(bp, x, zf_bp, False)
    e = _sosfilt_block(lp, y, zf_lp, True)
    out = np.minimum(np.maximum(e / mvc, 0.0), 1.0)
    return out, np.concatenate((zf_bp.ravel(), zf_lp.ravel()))


@dataclass
class EmgConfig:
    sample_rate: float = 1000.0  # Hz
    band: tuple[float, float] = (20.0, 450.0)  # Hz
    envelope_cutoff: float = 3.0  # Hz
    #: Envelope value at MVC per channel (biceps, triceps), in the raw signal's units.
    mvc: list[float] = field(default_factory=lambda: [1.0, 1.0])


class EmgProcessor:
    """Band-pass, rectify, envelope, normalize; the filter state is passed in and returned."""

    def __init__(self, config: EmgConfig | None = None):
        self.config = config = config or EmgConfig()
        fs = float(config.sample_rate)
        if fs <= 2.0 * config.band[1]:
            raise ValueError(f"EMG sample rate {fs} Hz is too low for the {config.band[1]} Hz band edge.")
        self._bp = butter(4, config.band, btype="bandpass", fs=fs, output="sos")
        self._lp = butter(2, config.envelope_cutoff, btype="lowpass", fs=fs, output="sos")
        self._mvc = np.asarray(config.mvc, float)
        if np.any(self._mvc <= 0):
            raise ValueError("EMG MVC values must be positive.")
        self.num_channels = len(self._mvc)
        self._bp_size = self._bp.shape[0] * 2
        self._lp_size = self._lp.shape[0] * 2
        self.state_size = self.num_channels * (self._bp_size + self._lp_size)

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.state_size)

    def process(self, samples: np.ndarray, state: np.ndarray):
        """Raw samples (n, channels) → (normalized activations (n, channels), new state)."""
        x = np.asarray(samples, float)
        if x.ndim != 2 or x.shape[1] != self.num_channels:
            raise ValueError(f"EMG block: expected (n, {self.num_channels}) samples, got {x.shape}.")
        # State layout: band-pass zi (sections, 2, channels), then low-pass zi, flattened.
        return _process_block(self._bp, self._lp, np.ascontiguousarray(x), np.ascontiguousarray(state, dtype=float),
                              self._mvc, self._bp_size * self.num_channels)

    def envelope(self, samples: np.ndarray) -> np.ndarray:
        """The un-normalized envelope of a whole recording (for MVC calibration)."""
        x = np.asarray(samples, float)
        y = sosfilt(self._bp, x, axis=0)
        return sosfilt(self._lp, np.abs(y), axis=0)


def co_contraction(activations: np.ndarray) -> np.ndarray:
    """a_cc = min(a_biceps, a_triceps) per sample; activations (n, 2) normalized."""
    a = np.asarray(activations, float)
    return np.min(a[:, :2], axis=1)


#: Artefact rejection of the MVC calibration (reject_artefacts): block length (s), the local level's
#: span in blocks either side, and the threshold in robust standard deviations of the rectified signal.
ARTEFACT_BLOCK_S = 0.05
ARTEFACT_SPAN_BLOCKS = 5
ARTEFACT_THRESHOLD = 8.0


def reject_artefacts(processor: EmgProcessor, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The raw EMG with its artefacts replaced by the local level, and the mask of the rejected
    samples: (cleaned (n, channels), rejected (n, channels)).

    A Hampel filter in blocks on the raw signal x, before any filtering (an artefact band-passed
    first rings for a quarter of a second at the band's 20 Hz edge): per 50 ms block, the median m
    of x and its median absolute deviation d; a block's local level is the median of m over the 11
    blocks around it (0.55 s), its local spread the median of d. A sample farther than
    8 × 1.4826 × spread from the level (eight robust standard deviations) is an artefact and takes
    the level's value. For Gaussian-like sEMG at a steady effort a sample that far out has a
    probability of 1e-15; the window being centred, a sustained contraction's first block already
    has the contraction's spread; an artefact shorter than half the span (a spike, a 20 ms burst of
    a loose electrode) does not move the medians, whatever its amplitude. The price: a real effort
    shorter than about 0.3 s, well above the level around it, is rejected as well (an MVC trial's
    contractions last seconds).
    """
    x = np.asarray(samples, float)
    fs = processor.config.sample_rate
    block = max(1, int(round(ARTEFACT_BLOCK_S * fs)))
    n_blocks = max(1, len(x) // block)
    blocks = x[:n_blocks * block].reshape(n_blocks, block, -1)
    m = np.median(blocks, axis=1)
    d = np.median(np.abs(blocks - m[:, None, :]), axis=1)
    size = (2 * ARTEFACT_SPAN_BLOCKS + 1, 1)
    level = median_filter(m, size=size, mode="nearest")
    spread = median_filter(d, size=size, mode="nearest")
    index = np.minimum(np.arange(len(x)) // block, n_blocks - 1)
    rejected = np.abs(x - level[index]) > ARTEFACT_THRESHOLD * 1.4826 * spread[index]
    return np.where(rejected, level[index], x), rejected


def mvc_from_recording(processor: EmgProcessor, samples: np.ndarray, percentile: float = 99.0,
                       reject: bool = True) -> np.ndarray:
    """MVC normalization values from a recording with maximal contractions: a high percentile of
    the envelope per channel, after its first 0.5 s (the filters' transient), of the signal with
    its artefacts rejected (reject_artefacts; ``reject=False`` keeps them: a 20 ms burst of a loose
    electrode then becomes the MVC, its envelope lasting some 0.7 s)."""
    env = processor.envelope(reject_artefacts(processor, samples)[0] if reject else samples)
    return np.percentile(env[int(0.5 * processor.config.sample_rate):], percentile, axis=0)
