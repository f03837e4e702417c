//! Every config the repository ships parses, and its model section resolves to a valid model.

mod common;

use sgm_train::TrainFile;

#[test]
fn every_shipped_config_parses_and_resolves() {
    let root = common::configs_dir();
    let files = common::shipped_configs();
    assert!(files.len() >= 20, "{} configs found", files.len());
    for path in files {
        let f = TrainFile::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        let model = f
            .model
            .resolve(8, 12, 0.4)
            .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
        model
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    let orth = TrainFile::load(&root.join("sim_orthogonality.toml")).unwrap();
    assert_eq!(
        orth.model
            .resolve(10, 20, 0.1)
            .unwrap()
            .community_orthogonality,
        1.0
    );
    let dmon = TrainFile::load(&root.join("sim_dmon.toml"))
        .unwrap()
        .model
        .resolve(10, 20, 0.1)
        .unwrap();
    assert_eq!(dmon.community_loss, sgm_model::CommunityLoss::Dmon);
    assert_eq!(dmon.community_graph, sgm_model::CommunityGraph::Affinity);
    assert!(dmon.community_log_degree && dmon.community_message_passing);
    assert_eq!(dmon.community_temperature, 0.25);
    assert_eq!(
        dmon.community_assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    // The paper's module where sim_orthogonality.toml says so.
    let orth = orth.model.resolve(10, 20, 0.1).unwrap();
    assert_eq!(orth.community_loss, sgm_model::CommunityLoss::Paper);
    assert_eq!(
        orth.community_assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    assert_eq!(orth.community_graph, sgm_model::CommunityGraph::Interaction);
    // The presets take the community module of design §13 (design §13); paper_reading the paper's.
    let cpu = sgm_model::SgmConfig::cpu();
    assert_eq!(cpu.community_loss, sgm_model::CommunityLoss::Dmon);
    assert_eq!(cpu.community_graph, sgm_model::CommunityGraph::Affinity);
    assert_eq!(
        cpu.community_assignment,
        sgm_model::CommunityAssignment::KMeans
    );
    let paper = cpu.paper_reading();
    assert_eq!(paper.community_loss, sgm_model::CommunityLoss::Paper);
    assert_eq!(
        paper.community_graph,
        sgm_model::CommunityGraph::Interaction
    );
    assert_eq!(
        paper.community_assignment,
        sgm_model::CommunityAssignment::Mlp
    );
    assert!(!paper.community_log_degree && !paper.community_message_passing);
}
