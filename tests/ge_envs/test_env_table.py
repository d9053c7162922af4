from ge_envs import ENV_IDS
from ge_envs.demo import main


def test_env_table_lists_every_id_with_its_optimal_return(capsys):
    main()
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in lines[2:]}
    assert list(rows) == list(ENV_IDS)
    assert rows["ChainMDP-v0"].split()[-1] == "11.000"  # value iteration over P
    assert rows["SparseMountainCar-v0"].split()[-2:] == [
        "0.000",
        "1.000",
    ]  # random never reaches the goal
