"""Moved to `act_sim_node.contract.messages` (and `.stamps`); this re-export stays until every
caller moved."""
from .contract.messages import (CONTROL_PERIOD_NS, MAX_IMAGE_SIDE_PX, REWARD_FIELDS,  # noqa: F401
                                MalformedMessage, clock_msg, command_msg, episode_frame_id,
                                episode_from_frame_id, header_key, image_msg, image_to_array,
                                joint_positions_from_msg, joint_state_msg, reward_from_msg, reward_msg,
                                sim_state_from_msg, sim_state_msg, stamp_for_step, step_for_stamp)
