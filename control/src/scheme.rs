//! The bilateral schemes of 001 (and one beyond it) as pure per-tick laws.
//!
//! Building blocks, each citing its equations:
//! * [`filter`]: the outgoing-wave low-pass filter and the filtered derivative;
//! * [`wave`]: wave variables (eqs 1.8, 4.4-4.5, Tables 1.3 and 4.4 of 001);
//! * [`peb`]: position-error-based coupling (eqs 1.1-1.3, 4.2-4.3, Table 4.2);
//! * [`kfb`]: kinesthetic-force-based (eq 4.1, Table 4.1) and four-channel (§1.5.4);
//! * [`wave_integral`], [`csm`]: the lossy-network variants (eqs 1.11-1.16);
//! * [`model_mediated`]: an on-line contact model sent instead of forces;
//! * [`passivity`]: the time-domain passivity observer and controller;
//! * [`bilateral`]: the laws above as one pair per scheme behind one interface.

pub mod bilateral;
pub mod csm;
pub mod filter;
pub mod kfb;
pub mod model_mediated;
pub mod passivity;
pub mod peb;
pub mod wave;
pub mod wave_integral;
