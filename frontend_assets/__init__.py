"""The teleop page: plain HTML, CSS and ES modules (no build step), shipped as this package's
data so that any install serves it; app.page finds and serves the files. No Python here."""
