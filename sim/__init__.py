"""PyBullet evaluation of task-informed grasps: scene, depth camera, floating gripper, lift/rotate/shake."""
