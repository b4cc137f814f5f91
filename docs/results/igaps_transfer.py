# IGAPS transfer: mean reward of the first 100 episodes on the target robot, against
# GAPS (same run seed) over the same global episodes.
import csv, statistics as st, sys
d, n = sys.argv[1], sys.argv[2]
ig, ga, tf = [], [], []
for r in range(10):
    f = int(list(csv.DictReader(open(f'{d}/igaps-{n}/run-{r:02d}/stages.csv')))[-1]['first_episode'])
    ri = [float(x['reward']) for x in csv.DictReader(open(f'{d}/igaps-{n}/run-{r:02d}/curve.csv'))]
    rg = [float(x['reward']) for x in csv.DictReader(open(f'{d}/gaps-{n}/run-{r:02d}/curve.csv'))]
    tf.append(f); ig.append(st.mean(ri[f:f+100])); ga.append(st.mean(rg[f:f+100]))
se = lambda v: st.stdev(v) / len(v) ** 0.5
print(f'{n} modules: last stage starts at episode {st.mean(tf):.0f} (mean); first 100 episodes there: '
      f'IGAPS {st.mean(ig):.2f} +- {se(ig):.2f}, GAPS {st.mean(ga):.2f} +- {se(ga):.2f}')
