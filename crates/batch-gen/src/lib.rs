//! `batch-gen`: the replay buffer and its file format, behavioural training,
//! and the batch types of the paper (final, concurrent, imitation, imperfect,
//! random). (Issue 5 fills it in.)
