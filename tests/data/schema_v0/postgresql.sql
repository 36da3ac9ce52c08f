-- benchd schema of release 0.1.0 (before Alembic), postgresql DDL as create_all emitted it.
-- Frozen test data: a database of the previous release is built from this file.

CREATE TABLE audit (
	id SERIAL NOT NULL, 
	at FLOAT NOT NULL, 
	actor VARCHAR(200) NOT NULL, 
	action VARCHAR(100) NOT NULL, 
	target VARCHAR(200) NOT NULL, 
	detail JSON NOT NULL, 
	PRIMARY KEY (id)
);

CREATE TABLE imus (
	id SERIAL NOT NULL, 
	serial VARCHAR(200) NOT NULL, 
	model VARCHAR(200) NOT NULL, 
	created_at FLOAT NOT NULL, 
	PRIMARY KEY (id), 
	UNIQUE (serial)
);

CREATE TABLE campaigns (
	id SERIAL NOT NULL, 
	imu_id INTEGER NOT NULL, 
	name VARCHAR(200) NOT NULL, 
	site JSON NOT NULL, 
	plates JSON NOT NULL, 
	initial_calibration JSON NOT NULL, 
	noise JSON NOT NULL, 
	sample_kind VARCHAR(20) NOT NULL, 
	sample_rate_hz FLOAT NOT NULL, 
	spec JSON NOT NULL, 
	created_at FLOAT NOT NULL, 
	created_by VARCHAR(200) NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(imu_id) REFERENCES imus (id)
);

CREATE TABLE datasets (
	id SERIAL NOT NULL, 
	campaign_id INTEGER NOT NULL, 
	plate VARCHAR(200) NOT NULL, 
	state VARCHAR(20) NOT NULL, 
	reason TEXT NOT NULL, 
	counts JSON NOT NULL, 
	quality JSON NOT NULL, 
	sample_path TEXT, 
	n_samples INTEGER NOT NULL, 
	checksum VARCHAR(64), 
	start_device_t FLOAT, 
	end_device_t FLOAT, 
	created_at FLOAT NOT NULL, 
	updated_at FLOAT NOT NULL, 
	sealed_at FLOAT, 
	created_by VARCHAR(200) NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(campaign_id) REFERENCES campaigns (id)
);

CREATE INDEX ix_datasets_campaign ON datasets (campaign_id);

CREATE INDEX ix_datasets_state ON datasets (state);

CREATE TABLE solves (
	id SERIAL NOT NULL, 
	campaign_id INTEGER NOT NULL, 
	status VARCHAR(20) NOT NULL, 
	progress FLOAT NOT NULL, 
	message TEXT NOT NULL, 
	options JSON NOT NULL, 
	inputs JSON NOT NULL, 
	software_version VARCHAR(100) NOT NULL, 
	result JSON, 
	error TEXT, 
	created_at FLOAT NOT NULL, 
	started_at FLOAT, 
	finished_at FLOAT, 
	created_by VARCHAR(200) NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(campaign_id) REFERENCES campaigns (id)
);

CREATE INDEX ix_solves_campaign ON solves (campaign_id);

CREATE TABLE certificates (
	id SERIAL NOT NULL, 
	number VARCHAR(100) NOT NULL, 
	solve_id INTEGER NOT NULL, 
	campaign_id INTEGER NOT NULL, 
	status VARCHAR(20) NOT NULL, 
	valid INTEGER NOT NULL, 
	verdict VARCHAR(40) NOT NULL, 
	reasons JSON NOT NULL, 
	supersedes_id INTEGER, 
	superseded_by_id INTEGER, 
	created_at FLOAT NOT NULL, 
	created_by VARCHAR(200) NOT NULL, 
	reviewed_at FLOAT, 
	reviewed_by VARCHAR(200), 
	issued_at FLOAT, 
	issued_by VARCHAR(200), 
	html TEXT, 
	sha256 VARCHAR(64), 
	PRIMARY KEY (id), 
	UNIQUE (number), 
	FOREIGN KEY(solve_id) REFERENCES solves (id), 
	FOREIGN KEY(campaign_id) REFERENCES campaigns (id), 
	FOREIGN KEY(supersedes_id) REFERENCES certificates (id)
);

CREATE INDEX ix_certificates_solve ON certificates (solve_id);

CREATE TABLE transitions (
	id SERIAL NOT NULL, 
	dataset_id INTEGER NOT NULL, 
	seq INTEGER NOT NULL, 
	device_t FLOAT, 
	host_t FLOAT NOT NULL, 
	from_state VARCHAR(20) NOT NULL, 
	to_state VARCHAR(20) NOT NULL, 
	reason TEXT NOT NULL, 
	actor VARCHAR(200) NOT NULL, 
	PRIMARY KEY (id), 
	CONSTRAINT uq_transitions_dataset_seq UNIQUE (dataset_id, seq), 
	FOREIGN KEY(dataset_id) REFERENCES datasets (id)
);
