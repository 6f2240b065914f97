"""Navigation, as Nav2 does it: costmap, planner, controller, localization, NavigateToPose.

Takes the simulator's odometry and scans and a goal pose; gives Twist commands,
a corrected pose belief and the action's status and feedback (``GoalStatus``).
``robot.Robot`` puts the simulator and the navigation stack together.
"""
