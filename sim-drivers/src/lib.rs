//! The simulated rig: a scene (object, background, light), stereo RGB cameras with blur and noise, and
//! stereo event cameras with the ESIM / v2e pixel model, all implementing the hal source traits.
