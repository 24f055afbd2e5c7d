# The joint (text + music) pretraining with the frame-aligned music path in the backbone from the start
# (model.frame_cond: music token k is also added to motion token k, besides cross-attention), so that
# alternating control of text and music (mofusion generate --text ... --music ... --gamma G) can follow
# the beat from a pretraining checkpoint, which no fine-tuning stage gives both signals to.
# Same data, steps and dropout as pretrain_joint; see benchmarks/README.md (music-to-dance, mixing) for
# the wall time and the machine.
extends: pretrain_joint
model:
  frame_cond: true
run:
  name: joint_frame_pretrain
