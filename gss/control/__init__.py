"""Model-based balance control: the action set, joint mapping B, control law and controllers."""
