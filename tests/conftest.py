"""Test session settings: Qt offscreen (no screen in CI)."""

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
