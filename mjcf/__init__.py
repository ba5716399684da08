"""The MuJoCo models and task files, shipped as package data (found through link.resources):
ur12e/ (the arm), gripper/, cell/ (cell.xml and the cell config cell.yaml) and tasks/ (the
built-in tasks and the generated suite, tasks/suite/). No code."""
