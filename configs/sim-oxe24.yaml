# Registry of the simulated Open-X-style corpus written by `rold sim generate`.
# Generated from tools/sim/src/corpus.cc (`rold sim registry`); do not edit by hand.
# Format: docs/registry.md (configs/oxe.yaml). Keys are relative to steps/.
version: 1
defaults:
  checks:
    min_steps: 16   # the action horizon h; the corpus has 5-step defective episodes
subsets:
  sim_fractal_ur5:
    format: tfds
    embodiment: sim_ur5
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: relative
      close_is_positive: true
    views:
      image: observation/image
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/base_pose_tool_reached, observation/gripper_closed]
  sim_bridge_widowx:
    format: tfds
    embodiment: sim_widowx
    action:
      keys: [action/world_vector, action/rotation_delta, action/open_gripper]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: false
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/state]
  sim_taco_play_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action/rel_actions_world]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: false
      range: [-1, 1]
    views:
      rgb_static: observation/rgb_static
      rgb_gripper: observation/rgb_gripper
    canonical_view: rgb_static
    instruction: observation/natural_language_instruction
    state: [observation/robot_obs]
  sim_jaco_play:
    format: tfds
    embodiment: sim_jaco
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: relative
      close_is_positive: true
    views:
      image: observation/image
      image_wrist: observation/image_wrist
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/joint_pos, observation/end_effector_cartesian_pos]
  sim_berkeley_autolab_ur5:
    format: tfds
    embodiment: sim_ur5
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: relative
      close_is_positive: true
    views:
      image: observation/image
      hand_image: observation/hand_image
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/robot_state]
  sim_viola_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      agentview_rgb: observation/agentview_rgb
      eye_in_hand_rgb: observation/eye_in_hand_rgb
    canonical_view: agentview_rgb
    instruction: observation/natural_language_instruction
    state: [observation/ee_states, observation/gripper_states]
  sim_roboturk_sawyer:
    format: tfds
    embodiment: sim_sawyer
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [0, 1]
    views:
      front_rgb: observation/front_rgb
    canonical_view: front_rgb
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
  sim_toto_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action/world_vector, action/rotation_delta, action/open_gripper]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
      absolute: true
    gripper:
      kind: binary
      close_is_positive: false
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/state]
  sim_language_table:
    format: tfds
    embodiment: sim_pusher
    action:
      keys: [action]
      index: [0, 1, -1, -1, -1, -1, -1]
      rotation: none
    views:
      rgb: observation/rgb
    canonical_view: rgb
    instruction: observation/natural_language_instruction
    state: [observation/effector_translation]
  sim_stanford_hydra_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [0, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state]
  sim_austin_buds_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
      scale: [0.0125, 0.0125, 0.0125, 1, 1, 1]
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state]
  sim_nyu_franka_play_sawyer:
    format: tfds
    embodiment: sim_sawyer
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: continuous
      close_is_positive: false
      range: [0, 1]
    views:
      image: observation/image
      image_additional_view: observation/image_additional_view
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_ucsd_kitchen_xarm:
    format: tfds
    embodiment: sim_xarm
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler_degrees
      absolute: true
      scale: [0.001, 0.001, 0.001, 1, 1, 1]
    gripper:
      kind: binary
      close_is_positive: false
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_austin_sailor_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state, observation/state_gripper]
  sim_austin_sirius_xarm:
    format: tfds
    embodiment: sim_xarm
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state]
  sim_iamlab_pickup_insert_xarm:
    format: tfds
    embodiment: sim_xarm
    action:
      keys: [action]
      index: [0, 1, 2, -1, -1, -1, 7]
      rotation: quaternion_xyzw
      rotation_offset: 3
      absolute: true
    gripper:
      kind: binary
      close_is_positive: false
      range: [0, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_tokyo_lsmo_ur5:
    format: tfds
    embodiment: sim_ur5
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: continuous
      close_is_positive: true
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_usc_cloth_sawyer:
    format: tfds
    embodiment: sim_sawyer
    action:
      keys: [action]
      index: [0, 1, 2, -1, -1, -1, 3]
      rotation: none
    gripper:
      kind: continuous
      close_is_positive: true
      range: [0, 0.800000012]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
  sim_utaustin_mutex_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
      scale: [1, 1, 1, 0.15, 0.15, 0.15]
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      image: observation/image
      wrist_image: observation/wrist_image
    canonical_view: image
    instruction: language_instruction
    language_embedding: language_embedding
    state: [observation/state]
  sim_dlr_edan_ur5:
    format: tfds
    embodiment: sim_ur5
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: binary
      close_is_positive: true
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_asu_table_top_xarm:
    format: tfds
    embodiment: sim_xarm
    action:
      keys: [action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
      absolute: true
    gripper:
      kind: continuous
      close_is_positive: true
      range: [0, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_nyu_rot_xarm:
    format: tfds
    embodiment: sim_xarm
    action:
      keys: [action]
      index: [0, 1, 2, -1, -1, -1, 7]
      rotation: quaternion_xyzw
      rotation_offset: 3
    gripper:
      kind: binary
      close_is_positive: true
      range: [-1, 1]
    views:
      image: observation/image
    canonical_view: image
    instruction: language_instruction
    state: [observation/state]
  sim_kuka_panda:
    format: tfds
    embodiment: sim_panda
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper:
      kind: relative
      close_is_positive: true
    views:
      image: observation/image
    canonical_view: image
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/gripper_closed]
  sim_berkeley_cable_routing_widowx:
    format: tfds
    embodiment: sim_widowx
    action:
      keys: [action/world_vector, action/rotation_delta]
      index: [0, 1, 2, 3, 4, 5, -1]
      rotation: euler
    views:
      image: observation/image
      top_image: observation/top_image
      wrist45_image: observation/wrist45_image
    canonical_view: image
    instruction: observation/natural_language_instruction
    state: [observation/robot_state]
  sim_gnm_wheeled_base:
    format: tfds
    embodiment: sim_stretch_base
    include: false
    exclude_kind: navigation
    reason: "wheeled-base navigation, no manipulation"
  sim_aloha_bimanual:
    format: tfds
    embodiment: sim_aloha
    include: false
    exclude_kind: bimanual
    reason: "bi-manual: two arms, 14-D action"
  sim_rpt_joint_jaco:
    format: tfds
    embodiment: sim_jaco
    include: false
    exclude_kind: ambiguous_action
    reason: "joint-space deltas only: no end-effector action to map to the unified 7-D space"
