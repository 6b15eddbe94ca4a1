"""The outside world's formats and wires: MVNX and EMG files (and the recorded operator that plays
them), the MVN network stream and its calibration to the operator, the Delsys Trigno client, the
gamepad, the robot over LCM; each parses, validates and reports its own health. AddOperatorSource
(operator_source.py) picks and calibrates one of them, or the synthetic operator."""
