"""Music features (AIST++'s 35-d set at the motion's frame rate): beats on a click track, frame counts,
windows, the per-song cache, and one-line errors for bad audio."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.formats import music as M
from mofusion.formats.audio import AudioError, write_wav

SR = 22050


def click_track(bpm: float, seconds: float, offset: float, sr: int = SR) -> tuple[np.ndarray, np.ndarray]:
    """(waveform, click times in s): 20 ms 1 kHz decaying bursts every 60 / bpm s from ``offset``."""
    t = np.arange(int(sr * seconds)) / sr
    y = np.zeros_like(t, dtype=np.float32)
    clicks = np.arange(offset, seconds - 0.05, 60.0 / bpm)
    n = int(0.02 * sr)
    burst = (np.sin(2 * np.pi * 1000 * t[:n]) * np.exp(-np.arange(n) / (0.004 * sr))).astype(np.float32)
    for c in clicks:
        i = int(round(c * sr))
        y[i: i + n] += burst
    return y, clicks


@pytest.fixture(scope="module")
def track():
    return click_track(120.0, 8.0, 0.25)


@pytest.mark.parametrize("fps", [30.0, 12.5])
def test_beats_sit_on_the_clicks_within_one_frame(track, fps):
    y, clicks = track
    f = M.music_features(y, SR, M.MusicFeatureOptions(fps=fps))
    assert f.shape == (int(np.floor(8.0 * fps)) + 1, M.MUSIC_DIM) and f.dtype == np.float32
    beats = np.flatnonzero(f[:, M.BEATS]) / fps
    assert len(beats) >= len(clicks) - 3  # the tracker may trim a beat at either end
    assert max(np.abs(clicks - b).min() for b in beats) * fps <= 1.0
    assert set(np.unique(f[:, [M.PEAKS, M.BEATS]])) <= {0.0, 1.0}
    assert np.isfinite(f).all()


def test_windows_match_the_motion_and_pad_past_the_song(track):
    f = M.music_features(track[0], SR, M.MusicFeatureOptions(fps=12.5))
    x, m = M.music_window(f, 10, 48)
    assert x.shape == (48, 35) and m.all() and np.array_equal(x, f[10:58])
    x, m = M.music_window(f, f.shape[0] - 8, 20)  # past the end: padded, masked
    assert m.sum() == 8 and not x[8:].any() and np.array_equal(x[:8], f[-8:])
    x, m = M.music_window(f, -3, 5)  # before the start
    assert list(m) == [False, False, False, True, True]


def test_files_of_any_format_and_rate_are_cached_by_content(tmp_path, track, monkeypatch):
    import soundfile

    y, _ = track
    ogg = tmp_path / "song.ogg"
    soundfile.write(str(ogg), np.repeat(y[:, None], 2, 1), SR, format="OGG")  # stereo Ogg Vorbis
    wav = tmp_path / "song44k.wav"
    write_wav(wav, np.interp(np.arange(int(len(y) * 44100 / SR)) * SR / 44100, np.arange(len(y)), y), 44100)
    cache = tmp_path / "cache"
    a = M.load_music_features(ogg, cache_dir=cache)
    b = M.load_music_features(wav, cache_dir=cache)
    assert a.shape == b.shape == (241, 35)
    assert np.abs(np.flatnonzero(a[:, M.BEATS])[:, None] - np.flatnonzero(b[:, M.BEATS])[None]).min(1).max() <= 1
    assert len(list(cache.glob("*.npy"))) == 2
    monkeypatch.setattr(M, "music_features", lambda *a, **k: pytest.fail("the cache was not used"))
    (tmp_path / "renamed.ogg").write_bytes(ogg.read_bytes())
    assert np.array_equal(M.load_music_features(tmp_path / "renamed.ogg", cache_dir=cache), a)  # by content
    # other options are another entry
    assert M.music_cache_key(ogg, M.MusicFeatureOptions(fps=12.5)) != M.music_cache_key(ogg, M.MusicFeatureOptions())


def test_bad_audio_gets_a_one_line_error_naming_the_file(tmp_path):
    silent = tmp_path / "silent.wav"
    write_wav(silent, np.zeros(SR * 2, dtype=np.float32), SR)
    short = tmp_path / "short.wav"
    write_wav(short, click_track(120.0, 0.1, 0.0)[0], SR)
    corrupt = tmp_path / "corrupt.ogg"
    corrupt.write_bytes(b"OggS" + bytes(range(200)))
    for path, what in ((silent, "silent"), (short, "too short"), (corrupt, "cannot read audio"),
                       (tmp_path / "missing.ogg", "no such audio file")):
        with pytest.raises(AudioError, match=what) as e:
            M.load_music_features(path, cache_dir=tmp_path / "cache")
        assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_silence_is_trimmed_at_both_ends_and_silent_audio_is_kept():
    from mofusion.formats.audio import trim_silence

    t = np.arange(int(1.5 * SR)) / SR
    tone = (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)
    x = np.concatenate([np.zeros(SR // 2, np.float32), tone, np.zeros(SR, np.float32)])
    y, (a, b) = trim_silence(x, SR)
    # the sounding part, to within one analysis frame (2,048 samples) at each end
    assert abs(a - SR // 2) <= 2048 and abs(b - (SR // 2 + tone.size)) <= 2048
    assert np.array_equal(y, x[a:b])
    quiet = np.zeros(SR, np.float32)
    assert trim_silence(quiet, SR)[1] == (0, SR) and trim_silence(quiet, SR)[0].size == SR


def _dist_s(beats: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Each beat's distance (s) to the nearest true beat."""
    return np.abs(np.asarray(beats)[:, None] - np.asarray(truth)[None]).min(1)


def test_the_beats_phase_follows_the_kick_where_the_off_beat_click_is_louder():
    """The built-in click track: a kick on each beat, a sharp click between. From its known tempo librosa
    tracks the clicks (half a period off); the low-band phase check puts the column on the kicks."""
    from mofusion.data.procedural import AUDIO_SR, synth_beats

    y, truth = synth_beats(8.0, 75.0, 0.05)
    ref = M.beat_times(M.music_features(y, AUDIO_SR, M.MusicFeatureOptions(beat_phase="tracker"), bpm=75.0), 30.0)
    ours = M.beat_times(M.music_features(y, AUDIO_SR, bpm=75.0), 30.0)
    assert np.median(_dist_s(ref, truth)) > 0.3  # the tracker alone: on the clicks, 0.4 s from the beats
    assert len(ours) >= len(truth) - 3 and _dist_s(ours, truth).max() <= 1.5 / 30.0
    # a track with onsets on its beats alone is left as the tracker put it (the moved beats land on silence)
    y, clicks = click_track(120.0, 8.0, 0.25)
    a = M.music_features(y, SR, M.MusicFeatureOptions(beat_phase="tracker"))
    assert np.array_equal(M.music_features(y, SR), a)
    with pytest.raises(ValueError, match="beat_phase='kick'"):
        M.music_features(y, SR, M.MusicFeatureOptions(beat_phase="kick"))
    # the rule itself: moved by half the median period when the moved beats are stronger, else kept
    env = np.zeros(100)
    env[[15, 35, 55, 75]] = 1.0
    assert M.beat_phase(np.array([5, 25, 45, 65]), env).tolist() == [15, 35, 55, 75]
    assert M.beat_phase(np.array([15, 35, 55, 75]), env).tolist() == [15, 35, 55, 75]
    assert M.beat_phase(np.array([15]), env).tolist() == [15]


def test_a_known_tempo_keeps_the_tracker_off_double_time_and_is_part_of_the_cache_key(tmp_path):
    """AIST++'s extraction starts the tracker at the song's tempo: on the built-in band at 75 bpm librosa's
    own estimate runs at double tempo, from the known tempo it keeps the song's."""
    from mofusion.data.procedural import AUDIO_SR, synth_band

    y, truth = synth_band(8.0, 75.0, 0.05, seed=10_000)
    est = M.beat_times(M.music_features(y, AUDIO_SR), 30.0)
    known = M.beat_times(M.music_features(y, AUDIO_SR, bpm=75.0), 30.0)
    assert np.median(np.diff(est)) == pytest.approx(0.4, abs=0.05)  # double time
    assert np.median(np.diff(known)) == pytest.approx(0.8, abs=0.05)
    assert np.median(_dist_s(known, truth)) <= 1.5 / 30.0
    wav = tmp_path / "band.wav"
    write_wav(wav, y, AUDIO_SR)
    opts = M.MusicFeatureOptions()
    assert M.music_cache_key(wav, opts, 75.0) != M.music_cache_key(wav, opts) == M.music_cache_key(wav, opts, None)
    assert np.array_equal(M.load_music_features(wav, cache_dir=tmp_path / "c", bpm=75.0)[:, M.BEATS],
                          M.music_features(y, AUDIO_SR, bpm=75.0)[:, M.BEATS])
    for bad in (0.0, -5.0, float("nan"), 1e4):
        with pytest.raises(ValueError, match=f"{wav}: tempo"):
            M.load_music_features(wav, cache_dir=tmp_path / "c", bpm=bad)


def test_untrimmed_beats_keep_the_quiet_ends_the_column_loses_and_match_it_inside():
    """librosa's end trim drops a click track's first click, and the clicks of a fade-out; the scoring beats
    (:func:`M.untrimmed_beat_times`) keep one beat a click, the beat column's beats among them."""
    y, clicks = click_track(120.0, 6.0, 0.25)
    t = np.arange(y.size) / SR
    for fade in (1.0, 0.1):  # the clicks after 4.6 s at full level, then at a tenth of it
        z = y * np.where(t > 4.6, fade, 1.0).astype(np.float32)
        column = M.beat_times(M.music_features(z, SR), 30.0)
        kept = M.untrimmed_beat_times(z, SR)
        assert len(kept) == len(clicks)
        assert np.abs(kept - clicks).max() * 30.0 <= 1.0  # one beat a click, within a frame
        assert np.abs(column[:, None] - kept[None]).min(1).max() < 1e-9  # the column's beats, unmoved
        assert len(column) <= len(clicks) - (1 if fade == 1.0 else 4)
        # no beat on the first or last analysis frame, where the tracker's programme puts one whatever it hears
        assert kept.min() > 0 and kept.max() < 6.0 - 0.5 / 30.0
    # where the low-band check moves the column by half a period (the built-in click track), the same shift
    from mofusion.data.procedural import AUDIO_SR, synth_beats

    z, truth = synth_beats(8.0, 75.0, 0.05)
    column = M.beat_times(M.music_features(z, AUDIO_SR, bpm=75.0), 30.0)
    kept = M.untrimmed_beat_times(z, AUDIO_SR, bpm=75.0)
    assert np.abs(column[:, None] - kept[None]).min(1).max() < 1e-9  # the column's beats, moved alike
    assert len(kept) > len(column) and _dist_s(kept, truth).max() <= 0.1  # on the kicks, not the clicks
    with pytest.raises(AudioError, match="quiet.wav: silent"):
        M.untrimmed_beat_times(np.zeros(SR, np.float32), SR, name="quiet.wav")
    with pytest.raises(ValueError, match="quiet.wav: tempo"):  # the tempo is checked before the audio
        M.untrimmed_beat_times(np.zeros(SR, np.float32), SR, name="quiet.wav", bpm=-1.0)
