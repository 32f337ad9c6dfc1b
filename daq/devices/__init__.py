"""Device drivers (`rft80`, `xbus`, `mvn`), each beside the pure codec of its protocol (`*_codec`)."""
