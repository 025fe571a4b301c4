//! STUB: pressure-map heat maps with overlays (being written).
