# pretrain_joint_frame with the built-in dances' music drawn as a randomised band (procedural.synth_band:
# key, chords, drums, bass and lead, each layer on or off with its own timbre) on the same beats, in place
# of the one click-and-kick track. A model trained on the click track reads the beat off its kick's MFCCs,
# and real songs' MFCCs lie 6-11 standard deviations away (benchmarks/README.md, stop 26); the band spreads
# timbre and harmony so that the beat has to come from the onsets. Same data otherwise, steps and dropout.
# Budget: 7,000 steps; wall time and results in benchmarks/README.md (stop 29).
extends: pretrain_joint_frame
data:
  sources:
    builtin:
      music: band
run:
  name: joint_frame_band_pretrain
