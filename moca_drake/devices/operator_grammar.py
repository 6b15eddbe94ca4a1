"""The one grammar of ``--operator``, written once: the CLI's help, OperatorSource.Parse's error and
the README quote it (tests/test_cli.py checks that they agree)."""

#: The operator sources of ``moca-drake run --operator`` (docs/operators.md).
OPERATOR_GRAMMAR = ("synthetic | mvnx:FILE[,emg:FILE[,mvc:FILE]] | "
                    "stream:[HOST:]PORT[,emg:trigno:HOST[/B/T],mvc:FILE][,calibration:FILE.mvnx] | gamepad | "
                    "webcam[:INDEX][,record:FILE.npz] | video:FILE | landmarks:FILE.npz")
