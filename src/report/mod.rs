//! Corridor comparison reports: plots ([`plot`], inline SVG) and the self-contained HTML report
//! with its `report.json` ([`html`]). The ratings themselves are in [`crate::rating`].

pub mod combined;
pub mod html;
pub mod markup;
pub mod plot;
pub mod structures;
