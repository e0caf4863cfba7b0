"""cqnas-train: offline pretraining on demonstrations, online fine-tuning in MuJoCo, LeRobot export."""
