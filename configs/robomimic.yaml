# Subset registry for robomimic downstream data (docs/registry.md). Each subset is one
# HDF5 file under --input (dataset: its path relative to --input). robomimic actions are
# OSC_POSE commands already scaled to [-1, 1]: [dpos 3, drot 3, gripper -1 open / +1 close]
# (the rotation part is controller units, not radians, so it is passed through, not
# converted). downstream: true keeps the original action distribution (no clipping, no
# rescaling), as the paper does for fine-tuning; statistics are still recorded.
version: 1
defaults:
  image_size: 224
  jpeg_quality: 90
  image_encoder: builtin
  text_encoder: hashed
  checks:
    min_steps: 1
    max_gripper_violation_share: 0.0
    max_bad_episode_share: 0.5
    max_clipped_share: 1.0

subsets:
  robomimic_lift_ph:
    dataset: lift/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: lift the cube
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  # The same demonstrations with the task's object state (cube position and orientation, as
  # robomimic's low_dim observations have it) in the low-dim input: privileged state, which
  # the paper's protocol rules out (rold eval refuses it unless allowed). For diagnosis (what
  # a policy does when its input carries the object) and the encoder probe's target.
  robomimic_lift_ph_object:
    dataset: lift/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: lift the cube
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos, obs/object]
  robomimic_lift_mh:
    dataset: lift/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: lift the cube
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  robomimic_can_ph:
    dataset: can/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: pick up the can and place it in the bin
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  robomimic_can_mh:
    dataset: can/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: pick up the can and place it in the bin
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  robomimic_square_ph:
    dataset: square/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: put the square nut on the peg
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  robomimic_square_mh:
    dataset: square/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: put the square nut on the peg
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  # Tasks of rold's simulated downstream suite that the robomimic release does not have
  # (`rold sim downstream`: docs/sim.md); same file layout and action convention.
  sim_insertion_ph:
    dataset: insertion/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: insert the square peg into the hole
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_insertion_mh:
    dataset: insertion/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: insert the square peg into the hole
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_button_ph:
    dataset: button/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: press the button
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_button_mh:
    dataset: button/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: press the button
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_drawer_ph:
    dataset: drawer/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: open the drawer
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_drawer_mh:
    dataset: drawer/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: open the drawer
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_assembly_ph:
    dataset: assembly/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: put the ring on the peg
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_assembly_mh:
    dataset: assembly/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: put the ring on the peg
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_hammer_ph:
    dataset: hammer/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: hammer the nail in
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_hammer_mh:
    dataset: hammer/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: hammer the nail in
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_bin_ph:
    dataset: bin/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: move the block into the other bin
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
  sim_bin_mh:
    dataset: bin/mh/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image}
    instruction_text: move the block into the other bin
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
