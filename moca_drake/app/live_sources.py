"""What a run says of its live sources as it goes (moca_drake.app.scenarios.ScenarioRun.Run): an MVN
stream with no sender, live EMG gone bad, a camera gone, once each until they are well again; and
what a loop that fell behind its live operator says."""

import os

#: With a live MVN stream, the time without any datagram (s) after which a warning is printed.
NO_SENDER_WARNING_S = 2.0


class LiveSourceHealth:
    """The live sources of a run (Teleoperation.live: ``mvn_stream``, ``trigno``, ``camera``),
    checked at each chunk's end: each trouble said once, again only after the source was well."""

    def __init__(self, live: dict):
        self.receiver, self.trigno, self.camera = live.get("mvn_stream"), live.get("trigno"), live.get("camera")
        self._silence_warned = self._emg_warned = self._camera_warned = False

    def Check(self, t: float, warn) -> None:
        receiver, trigno, camera = self.receiver, self.trigno, self.camera
        if receiver is not None and not self._silence_warned and t >= NO_SENDER_WARNING_S and receiver.received == 0:
            self._silence_warned = True
            warn(f"moca-drake: warning: no MVN datagram on {receiver.host}:{receiver.port} in the first "
                 f"{NO_SENDER_WARNING_S:.0f} s (is MVN streaming to this address and port?); the base stays "
                 "stopped until a valid stream arrives.")
        if trigno is not None:
            status = trigno.status()
            bad = status["stalled"] or not status["connected"] or status["flat"]
            if bad and not self._emg_warned and t >= 0.5:
                self._emg_warned = True
                what = ("a flat channel (a sensor off or unpaired?)" if status["flat"] else
                        f"no EMG frame for {status['age']:.2f} s" if status["connected"] else "the connection lost")
                warn(f"moca-drake: warning: live EMG: {what} at t = {t:.1f} s; the stiffness is at its floor until "
                     "the EMG is good again.")
            elif not bad:
                self._emg_warned = False
        if camera is not None:
            status = camera.status()
            gone = status["ended"] or status["age_s"] is None or status["age_s"] > 1.0
            if gone and not self._camera_warned:
                self._camera_warned = True
                what = (f"the camera process failed ({status['error']})" if status["error"] else
                        "the camera stopped" if status["ended"] else "no frame for 1 s")
                warn(f"moca-drake: warning: webcam: {what} at t = {t:.1f} s; the operator is lost, the base "
                     "stopped.")
            elif not gone:
                self._camera_warned = False


def LagWarning(lag: float, t: float, paced: list, stop_s: float) -> str:
    """What a loop that fell ``lag`` s behind its live operator at ``t`` says, once: how fast it ran
    over ``paced`` ((wall clock, simulated time) pairs of the last seconds), the load it can see on
    the machine's cores, and that it stops whenever it falls ``stop_s`` behind."""
    (w0, t0), (w1, t1) = paced[0], paced[-1]
    rate = f"{(t1 - t0) / (w1 - w0):.2f}x real time over the last {w1 - w0:.1f} s" if w1 > w0 else "slower than real time"
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
        seen = (f"; the machine's load is {load:.1f} on {cores} cores" +
                (": other processes share them" if load > cores else ""))
    except OSError:
        seen = ""
    return (f"moca-drake: warning: the loop is {lag:.2f} s behind the live operator at t = {t:.1f} s (it ran at "
            f"{rate}{seen}); the operator's frames are too old to act on: the operator counts as lost for a "
            f"moment (the base ramps to rest, the arm holds) and the loop is paced again from here, each time it "
            f"falls {stop_s} s behind (metric pacing_stops; said once).")
