// registry_seeds() and run_config_seeds(): YAML texts in the forms docs/registry.md and
// docs/training.md describe (the shapes of configs/*.yaml, shortened), flow and block style,
// comments, anchors and aliases.
#include <string>
#include <vector>

#include "seed_corpus.h"

namespace rold::fuzz {

std::vector<std::string> registry_seeds() {
  return {
      // TFDS subsets of both families; they resolve against tfds_episode_spec() or name a key.
      R"(version: 1
defaults:
  image_size: 224
  jpeg_quality: 90
  keep_jpeg: true
  image_encoder: builtin
  text_encoder: hashed
  low_quantile: 0.01
  high_quantile: 0.99
  checks:
    min_steps: 16
    max_position_jump: 1.0
    max_rotation_jump: 0
    max_gripper_violation_share: 0.05
    max_bad_episode_share: 0.5
    max_clipped_share: 0.1
subsets:
  dict_family:
    embodiment: franka
    action: {keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action],
             index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}
    views: {image: observation/image, wrist: observation/wrist_image}
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/state]
  flat_family:
    action: {keys: [action], index: [0, 1, 2, null, -1, 5, 6], rotation: quaternion, scale: [1, 1, 1, 2, 2, 2]}
    gripper: {kind: binary, close_is_positive: false, range: [0, 1], tolerance: 0.05}
    views: {image: observation/image}
    instruction_text: pick up the block
    state: observation/state
    checks: {min_steps: 2}
  excluded_nav:
    include: false
    exclude_kind: navigation
    reason: a mobile base, no arm
)",
      // robomimic (downstream) entries.
      R"(# robomimic
version: 1
defaults: {image_size: 84, jpeg_quality: 75, image_encoder: none, text_encoder: "hashed:64",
           checks: {min_steps: 1, max_clipped_share: 1.0}}
subsets:
  robomimic_lift_ph:
    dataset: lift/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler, absolute: false, scale: 1.0}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: lift the cube
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat]
  robomimic_can_ph:
    dataset: can/ph/image.hdf5
    format: robomimic
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler, rotation_offset: [0, 0, 1.5707963]}
    gripper: {kind: none, close_is_positive: true}
)",
      // Anchors and aliases, and an excluded subset of every kind.
      R"(version: 1
subsets:
  a: &entry
    action: &act {keys: [action], index: [0, 1, 2, 3, 4, 5, 6], rotation: rotvec}
    gripper: {kind: relative, close_is_positive: true}
  b: *entry
  c: {action: *act, gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}, views: {image: observation/image}}
  d: {include: false, exclude_kind: bimanual, reason: two arms}
  e: {include: false, exclude_kind: ambiguous_action, reason: "unit unknown"}
  f: {include: false, exclude_kind: erratic, reason: 'jumps'}
  g: {include: false, exclude_kind: other, reason: >-
        folded text}
)",
  };
}

std::vector<std::string> run_config_seeds() {
  return {
      R"(# pre-training the ATA
run: runs/pretrain/ata
stage: ata
seed: 1
threads: 2
data:
  shards: shards/oxe
  horizon: 16
  subsets: [bridge, fractal20220817_data]
  weights: {bridge: 2.0, fractal20220817_data: 1}
  val_fraction: 0.05
  use_state: false
  block_episodes: 64
  windows_per_episode: 8
model:
  preset: paper
  dropout: 0.1
train: {batch: 512, steps: 200000, log_every: 50}
optim: {peak_lr: 1.0e-4, warmup: 1000, min_lr: 0.0, clip_norm: 1.0, kl_weight: 0.01, ema_decay: 0.999,
        beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0, decoupled: true}
validation: {every: 1000, windows: 1024}
checkpoint: {every_steps: 2000, every_minutes: 30, keep: 3}
status: {every_seconds: 5}
)",
      R"(run: runs/finetune/lift_ph
stage: finetune
lpg_kind: lpg_regress
data: {shards: shards/downstream, subsets: [robomimic_lift_ph], use_state: true, all_views: true}
init: {ata: runs/pretrain/ata, lpg: runs/pretrain/lpg}
model: {preset: tiny}
train: {batch: 32, finetune_ata_steps: 2000, steps: 2000, scale_latents: true, lpg_latent: mean, stop_after: 100}
)",
      R"(run: "runs/x"
stage: lpg
data: {shards: 's'}
init: {ata: none2}
train: {steps: 1}
)",
      "run: r\nstage: dp\ndata: {shards: s}\ninit: {model: runs/pre/model.safetensors}\n",
      "run: r\nstage: finetune\ndata: {shards: s}\ninit: {ata: none, lpg: none}\nmodel: {}\n",
      R"({"run": "r", "stage": "act", "data": {"shards": "s", "horizon": 8}, "optim": {"peak_lr": 0.001}})",
  };
}

}  // namespace rold::fuzz
