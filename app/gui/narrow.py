"""On a phone the teleop page's own controls float over the 3-D view (frontend_assets/phone.js and
teleop.css), so viser's control panel must not open over them: a tab whose viewer is narrower than
the page's phone breakpoint gets its panel minimized to its title bar when it connects (one tap on
the bar opens it). Wider tabs keep the panel as it is. Per tab (ClientHandle.gui), so a desktop
next to a phone keeps its open panel."""

from __future__ import annotations

import logging

import viser

log = logging.getLogger(__name__)

#: The page's phone layout starts below 36em (576 px at the default 16 px font size) [px].
NARROW_VIEWER_PX = 576


def minimize_panel_on_narrow_tabs(server: viser.ViserServer, narrow_px: int = NARROW_VIEWER_PX) -> None:
    """From now on, minimize viser's panel in every tab whose viewer is narrower than narrow_px."""

    def on_connect(client: viser.ClientHandle) -> None:
        width = client.camera.image_width  # the viewer canvas' width [px], from its first camera
        if 0 < width < narrow_px:
            client.gui.main_panel.minimize()
            log.debug("viser tab %s is %d px wide: panel minimized", client.client_id, width)

    server.on_client_connect(on_connect)
