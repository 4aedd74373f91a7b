//! `eval`: returns, value estimates and Monte Carlo true values as the paper
//! measures them; MCAP run logs; `inspect` tables and paper-style figures.
//! (Issue 6 fills it in.)
